"""The core library: everything rigless computes, with no server, rendering, plugin host or clients.

Its sub-packages follow the concepts of the method, each importing only the ones before it in
this list (and the two shared modules, :mod:`~engine.core.checks` for checked user input and
:mod:`~engine.core.files` for workspace paths and atomic writes):

- :mod:`~engine.core.geometry`: meshes and the files they come from, shells, sections, rays, test shapes.
- :mod:`~engine.core.poses`: rigid transforms, rotations, example poses, blending, the pose-space search.
- :mod:`~engine.core.deformation`: the Laplacian, frames, linear systems, the deformer, refinement, volume.
- :mod:`~engine.core.rigging`: handles, selection, the brush, body frames, joints, the humanoid rig.
- :mod:`~engine.core.motion`: paths, animation, the walk, walk metrics, motion clips and retargeting.
- :mod:`~engine.core.export`: USD, glTF, PC2 and OBJ/PLY sequences, and scene files.
"""
