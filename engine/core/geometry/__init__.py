"""Geometry and the files it comes from: the welded triangle :class:`~engine.core.geometry.mesh.Mesh`,
its readers (OBJ/PLY/STL through :mod:`~engine.core.geometry.meshio`, skinned glTF/VRM in
:mod:`~engine.core.geometry.gltfread`, binary FBX in :mod:`~engine.core.geometry.fbxread`, the
file's skin in :mod:`~engine.core.geometry.skin`), per-corner attributes, distinct rows, the
shells a character is built from and where they touch, plane sections, ray casting, the voxel
proxy surface of many-shell bodies and the generated test shapes. Nothing here knows about
handles, poses or deformation.
"""
