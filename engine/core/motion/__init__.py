"""Motion: constraint :mod:`~engine.core.motion.paths` and the frames they give
(:mod:`~engine.core.motion.animation`), the procedural walk (:mod:`~engine.core.motion.gait`) and
the figures that judge it (:mod:`~engine.core.motion.walkmetrics`), and motion capture: BVH and
glTF :mod:`~engine.core.motion.clips` played on a rigged mesh by
:mod:`~engine.core.motion.retarget`, their feet planted where :mod:`~engine.core.motion.footing`
finds them on the ground.
"""
