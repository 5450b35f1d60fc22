"""Which vertex groups are handles: the user's names or patterns, and the empty groups left out (no bpy)."""

import fnmatch


def pick_handles(counts, spec=""):
    """Handle names chosen from an object's vertex groups.

    Parameters
    ----------
    counts : dict
        ``{group name: number of vertices with a weight > 0}`` in the object's group order.
    spec : str
        Comma-separated group names or shell patterns (``h_*`` picks every group whose name starts
        with ``h_``); empty picks every group.

    Returns
    -------
    handles : list of str
        Picked groups that have weighted vertices, in group order.
    empty : list of str
        Picked groups without any, which cannot be handles (reported to the user).

    Raises
    ------
    ValueError
        An entry of ``spec`` matches no group (a typo must not drop a handle silently).
    """
    entries = [entry.strip() for entry in spec.split(",") if entry.strip()] or ["*"]
    picked = set()
    for entry in entries:
        matched = {name for name in counts if fnmatch.fnmatchcase(name, entry)}
        if not matched:
            raise ValueError(f"no vertex group matches '{entry}'; the groups are {', '.join(counts) or 'none'}")
        picked |= matched
    chosen = [name for name in counts if name in picked]
    return [name for name in chosen if counts[name]], [name for name in chosen if not counts[name]]
