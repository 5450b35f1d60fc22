"""Rigging: the rigid :mod:`~engine.core.rigging.handles` an artist paints, the
:mod:`~engine.core.rigging.selection` rules and the geodesic :mod:`~engine.core.rigging.brush`
that make them, and the one-command humanoid rig: a body frame
(:mod:`~engine.core.rigging.bodyframe`), joints from the geometry
(:mod:`~engine.core.rigging.joints`) or from a file's skin (:mod:`~engine.core.rigging.skinrig`),
the handles and example poses of :mod:`~engine.core.rigging.humanoid` (walk poses in
:mod:`~engine.core.rigging.walkposes`, posing poses in :mod:`~engine.core.rigging.posingposes`),
and the generated test biped (:mod:`~engine.core.rigging.characters`).
"""
