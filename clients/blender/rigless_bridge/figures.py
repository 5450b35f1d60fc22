"""A walk's quality figures from its job result, as one line for the user (no bpy).

The engine adds figures to walk results over time; the bridge shows whichever of
:data:`WALK_FIGURES` a result holds.
"""

import numbers

import numpy as np

#: Result fields that rate a walk, in the order they are shown (as ``rigless walk`` does); the
#: engine's ``warning`` (e.g. that the clip is strained) comes last, in capitals.
WALK_FIGURES = ("max_strain", "max_foot_slide", "knee_flexion", "max_folded_faces", "loop_error", "warning")


def walk_figures(result):
    """``{name: value}`` of the quality figures that ``result`` (a ``job.result`` map) holds.

    A figure the engine sends as null (e.g. ``knee_flexion`` of a mesh without joints, the
    ``loop_error`` of a walk that is not a cycle, the ``warning`` of a sound clip) is not held.
    """
    return {name: result[name] for name in WALK_FIGURES if result.get(name) is not None}


def describe(figures):
    """``"max strain 0.0312, max foot slide 0.000412"``: each figure by name, numbers to 3 digits.

    A map shows as ``name (key value, ...)``; an array as its values, or its range when long;
    the ``warning`` as its text in capitals.
    """
    return ", ".join(value.upper() if name == "warning" else f"{name.replace('_', ' ')} {_value(value)}"
                     for name, value in figures.items())


def _value(value):
    if isinstance(value, dict):
        return "(" + ", ".join(f"{k} {_value(v)}" for k, v in value.items()) + ")"
    if isinstance(value, numbers.Number):
        return f"{value:.3g}"
    values = np.asarray(value, dtype=float).ravel()
    if len(values) <= 4:
        return " ".join(f"{v:.3g}" for v in values)
    return f"{values.min():.3g}..{values.max():.3g}"
