"""Deformation: rotation-invariant Laplacian editing. The cotangent
:mod:`~engine.core.deformation.laplacian`, the smoothed-mesh :mod:`~engine.core.deformation.frames`
that carry the differential coordinates, the constrained least-squares
:mod:`~engine.core.deformation.systems` and their CHOLMOD :mod:`~engine.core.deformation.linsolve`,
the :class:`~engine.core.deformation.deformer.Deformer` that ties them to handles, the ARAP-style
:mod:`~engine.core.deformation.refine`, volume keeping (:mod:`~engine.core.deformation.volume`,
:mod:`~engine.core.deformation.thickness`), :mod:`~engine.core.deformation.strainlimit`, painted :mod:`~engine.core.deformation.rigidity`, the
:mod:`~engine.core.deformation.quality` metrics, and linear/dual-quaternion
:mod:`~engine.core.deformation.skinning` as comparison baselines.
"""
