"""Shipped exporters plugin: OBJ / PLY sequences, PC2, USD and glTF, by file extension.

Every exporter is ``export(path, faces (m,3), frames_vertices (N,n,3), fps, **options) ->
[paths written]`` with positions in metres (Y up); :func:`engine.export.export` picks one by
``path``'s extension.
"""

from plugins.exporters.gltf import export_gltf
from plugins.exporters.pc2 import export_pc2
from plugins.exporters.sequences import export_obj_sequence, export_ply_sequence
from plugins.exporters.usd import export_usd

NAME = "exporters"
VERSION = "1.0"


def register(api):
    api.exporter(".obj")(export_obj_sequence)
    api.exporter(".ply")(export_ply_sequence)
    api.exporter(".pc2")(export_pc2)
    api.exporter(".usda", ".usdc", ".usd")(export_usd)
    api.exporter(".glb", ".gltf")(export_gltf)
