"""The add-on's preferences (Edit > Preferences > Add-ons > rigless bridge): where the engine is.

Connection settings belong to the user, not to a .blend file, so they live here: the endpoint,
the CURVE key files for an engine bound beyond loopback, the timeout of one-off commands and,
for an engine on this machine, its workspace folder.
"""

import os

import bpy
from bpy.props import FloatProperty, StringProperty


class RiglessPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    endpoint: StringProperty(name="Endpoint", default="tcp://127.0.0.1:5557",
                             description="The engine's request endpoint (rigless serve --endpoint)")
    server_key: StringProperty(name="Server public key", subtype="FILE_PATH",
                               description="CURVE: the engine's public key file (rigless keys); empty for loopback")
    client_key: StringProperty(name="Client secret key", subtype="FILE_PATH",
                               description="CURVE: this client's secret key file (rigless keys)")
    timeout: FloatProperty(name="Timeout", default=5.0, min=0.1, unit="TIME_ABSOLUTE",
                           description="Seconds to wait for one-off commands (connect, send); uploads add "
                                       "time for their size")
    workspace: StringProperty(name="Engine workspace", subtype="DIR_PATH",
                              description="The engine's workspace folder (rigless serve --workspace) when it runs "
                                          "on this machine: Retarget checks that the clip lies inside")

    def draw(self, context):
        for name in ("endpoint", "server_key", "client_key", "timeout", "workspace"):
            self.layout.prop(self, name)

    def curve(self):
        """The client's ``curve`` option from the key files, or None for a loopback engine."""
        from . import remote

        return remote.curve_option(*(os.path.expanduser(path) if path else ""
                                     for path in (self.server_key, self.client_key)))


def get(context=None):
    """This add-on's :class:`RiglessPreferences`."""
    return (context or bpy.context).preferences.addons[__package__].preferences


CLASSES = (RiglessPreferences,)
