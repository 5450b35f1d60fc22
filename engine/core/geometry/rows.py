"""Distinct rows of an array by one sort: faces, edges, welded positions, corner attributes.

``np.unique(rows, axis=0)`` compares rows as opaque records, which at millions of rows (a
2M-vertex mesh has 12M half-edges) is tens of times slower than one stable sort; integer rows
whose range allows it are sorted as one packed ``int64`` key.

Examples
--------
>>> first, inverse, counts = unique_rows(np.array([[2, 1], [0, 5], [2, 1]]))
>>> first.tolist(), inverse.tolist(), counts.tolist()
([1, 0], [1, 0, 1], [1, 2])
"""

import numpy as np


def unique_rows(rows):
    """The distinct rows of ``rows (k,c)`` (numbers), in lexicographic order.

    Returns
    -------
    first : (u,) int64
        Position of each distinct row's first occurrence.
    inverse : (k,) int64
        Which distinct row each row is.
    counts : (u,) int64
        How often each distinct row occurs.
    """
    keys = _packed(rows)
    order = np.lexsort(rows.T[::-1]) if keys is None else np.argsort(keys, kind="stable")
    ordered = rows[order] if keys is None else keys[order][:, None]
    starts = np.ones(len(rows), dtype=bool)
    starts[1:] = (ordered[1:] != ordered[:-1]).any(axis=1)
    inverse = np.empty(len(rows), dtype=np.int64)
    inverse[order] = np.cumsum(starts) - 1
    first = np.flatnonzero(starts)
    return order[first], inverse, np.diff(np.append(first, len(rows)))


def _packed(rows):
    """Integer rows ``(k,c)`` as one ``int64`` key each, ordered like the rows; None if they do not fit."""
    if rows.dtype.kind not in "iu" or not rows.size:
        return None
    lo, span = int(rows.min()), int(rows.max()) - int(rows.min()) + 1
    if span ** rows.shape[1] >= 1 << 62:
        return None
    keys = np.zeros(len(rows), dtype=np.int64)
    for column in rows.T:
        keys = keys * span + (column.astype(np.int64) - lo)
    return keys
