"""The pose tests' example library on the ``limb`` fixture (tests/core/conftest.py)."""

from engine.core.poses.library import PoseLibrary

Y = (0.0, 1.0, 0.0)


def library(deformer):
    lib = PoseLibrary(deformer.centers)
    lib.create("bend")
    lib.step("bend", ["tip", "end"], rotate={"axis": Y, "angle": 60})
    lib.create("lift")
    lib.step("lift", ["tip", "end"], translate=(0.2, 0.1, 0.0))
    return lib
