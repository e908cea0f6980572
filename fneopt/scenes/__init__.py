"""Built-in scenes: lattices, the ball in a groove, jammed soft-sphere packings.

``fneopt.scenes.jammed`` is the function (:func:`fneopt.scenes.jammed.jammed`); its module stays
importable as ``from fneopt.scenes.jammed import jammed``.
"""

from __future__ import annotations

from fneopt.scenes.groove import groove, groove_bounds
from fneopt.scenes.jammed import jammed  # binds the function over the submodule of the same name
from fneopt.scenes.lattices import fcc, simple_cubic, square, triangular
from fneopt.scenes.response import response_square as response_square
from fneopt.scenes.response import response_triangular as response_triangular

SCENE_NAMES = ("triangular", "square", "fcc", "simple-cubic", "groove", "jammed")

__all__ = ["SCENE_NAMES", "fcc", "groove", "groove_bounds", "jammed", "simple_cubic", "square", "triangular"]
