"""Uniform (flat-measure) sampling of force polytopes, its diagnostics and statistics.

Modules (import from them directly; this package imports nothing). The reduced polytope the
sampler walks in (linear form, implicit equalities, reduction to the affine hull) is its own layer,
:mod:`fneopt.polytope`, below the sampler and the analyses.

- :mod:`~fneopt.sampling.billiard`: the billiard walk (straight runs with specular reflections; the default);
- :mod:`~fneopt.sampling.phases`: rounding while sampling (MMCS-style phases of the billiard walk);
- :mod:`~fneopt.sampling.hit_and_run`: the batched hit-and-run walk (coordinate / random directions);
- :mod:`~fneopt.sampling.local_basis`, :mod:`~fneopt.sampling.sparse_walk`: coordinate hit-and-run along a
  sparse basis of local self-stress states (sets too large for the billiard walk's Gram matrix);
- :mod:`~fneopt.sampling.kernels`: compiled (numba) walk kernels and rank scores for the diagnostics;
- :mod:`~fneopt.sampling.rounding`: Dikin-ellipsoid and pilot-covariance rounding;
- :mod:`~fneopt.sampling.diagnostics`: bulk and folded ESS, rank-normalised split R-hat, :class:`MixingWarning`;
- :mod:`~fneopt.sampling.sampler`: :func:`sample`, the whole pipeline, and :class:`SampleResult`;
- :mod:`~fneopt.sampling.statistics`: P(f), P(p), angle-resolved forces, eta_1, eta_2, tail fits;
- :mod:`~fneopt.sampling.umbrella`: umbrella sampling of tails in adaptive windows;
- :mod:`~fneopt.sampling.export`: the reduced polytope for other samplers (npz, hopsy, mps).
"""
