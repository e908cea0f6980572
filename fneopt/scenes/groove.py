"""A ball resting in a V-shaped groove (Fig. 2 of the FNE review), the walls as fixed grains.

Geometry: ball of diameter 1 at the origin, weight ``W`` along -y. Each wall makes the angle
``alpha = opening / 2`` with the vertical, so the wall normals (pointing from the wall into the
ball) are ``n_L = (cos alpha, sin alpha)`` and ``n_R = (-cos alpha, sin alpha)``. Contact 0 is
the left wall, contact 1 the right wall; in both, grain i is the wall and j the ball.

Closed form (derived in tests/test_groove.py and docs in README): torque balance gives
``ft_R = -ft_L``, x balance ``fn_L = fn_R = F`` and y balance ``2 F sin(alpha) + 2 ft_L cos(alpha) = W``.
With ``|ft| <= mu F``:

- ``F`` in ``[W / (2 (sin a + mu cos a)),  W / (2 (sin a - mu cos a))]`` (upper bound infinite
  when ``mu >= tan a``: the ball can be wedged arbitrarily hard);
- ``ft_L = (W - 2 F sin a) / (2 cos a)`` in ``[-mu W / (2 (sin a - mu cos a)),  mu W / (2 (sin a + mu cos a))]``.
"""

from __future__ import annotations

import numpy as np

from fneopt.errors import ModelError
from fneopt.network import Network


def groove(opening_deg: float = 90.0, weight: float = 1.0) -> Network:
    """The ball-in-a-groove network; ``opening_deg`` is the angle between the walls (0 < it < 180).

    Returns
    -------
    Network
        One ball under its weight between two fixed walls.
    """
    if not (0.0 < float(opening_deg) < 180.0):
        raise ModelError(f"groove opening angle must be between 0 and 180 degrees, got {opening_deg!r}")
    if not np.isfinite(weight) or weight <= 0:
        raise ModelError(f"groove weight must be positive, got {weight!r}")
    alpha = np.radians(opening_deg) / 2
    n_left = np.array([np.cos(alpha), np.sin(alpha)])
    n_right = np.array([-np.cos(alpha), np.sin(alpha)])
    ball = np.zeros(2)
    position = np.array([ball, ball - n_left, ball - n_right])  # ball, left wall, right wall
    return Network.from_arrays(
        position,
        [0.5, 0.5, 0.5],
        i=[1, 2],
        j=[0, 0],
        load=[[0.0, -float(weight)], [0.0, 0.0], [0.0, 0.0]],
        fixed=[False, True, True],
        source=f"groove(opening={opening_deg:g} deg, weight={weight:g})",
        metadata={"scene": "groove", "opening_deg": float(opening_deg), "weight": float(weight)},
    )


def groove_bounds(opening_deg: float, weight: float, mu: float) -> dict[str, tuple[float, float]]:
    """Closed-form (min, max) of fn and ft at both contacts; see the module docstring.

    Returns
    -------
    dict
        The closed-form bounds of the two wall contacts.
    """
    a = np.radians(opening_deg) / 2
    s, c = np.sin(a), np.cos(a)
    if mu == 0:
        f = weight / (2 * s)
        return {"fn_left": (f, f), "fn_right": (f, f), "ft_left": (0.0, 0.0), "ft_right": (0.0, 0.0)}
    f_min = weight / (2 * (s + mu * c))
    f_max = weight / (2 * (s - mu * c)) if mu * c < s else np.inf
    t_max = mu * weight / (2 * (s + mu * c))
    t_min = -mu * weight / (2 * (s - mu * c)) if mu * c < s else -np.inf
    return {"fn_left": (f_min, f_max), "fn_right": (f_min, f_max),
            "ft_left": (t_min, t_max), "ft_right": (-t_max, -t_min)}
