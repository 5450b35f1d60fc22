"""Joint positions of an upright humanoid from cross-sections: a skeleton approximation.

Legs and trunk come from sections across the up axis (outer loops only, see
:func:`engine.core.rigging.bodyframe.big_loops`): the legs are the two loops below the crotch, which is
where they end if a trunk section no wider than both follows at once (found to a fraction of a
percent of the height by bisection; a scan's genitals or a last gap between the thighs may come
first). Legs that end in a wider section, in clutter, or below a fifth of the height disappear
into a robe or skirt, and proportions place the crotch instead. The neck is the thinnest trunk
section between the shoulders and the head. Each arm is sliced across its own axis, re-fitted
to the section centroids, from the fingertip (the mesh's extreme point on that side) inwards,
first aimed at where an adult's shoulder is and, if its sections lose that line, at the armpit
a sweep from the fingertip finds: the shoulder is one arm radius inside the plane where the
arm's section merges into the trunk's (the armpit), the wrist the thinnest section within 5 %
of the arm's length of where proportions put it. An arm whose sections never come free of the
body (fused to it or to a robe, or missing) hangs straight down from where an adult's shoulder is.

Joint heights along the limbs use adult proportions (Winter, *Biomechanics and Motor Control
of Human Movement*): ankle centre at 4.3 % of the height, knee at 52 % of the way from ankle
to hip, elbow at 56 % of the way from shoulder to wrist, wrist 24.5 % of the arm's length
from the fingertip; the hip centre sits 3 % of the height above the crotch, between the thigh
sections' centroids just below it (or, in a robe, at the last height showing both legs).
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from engine.core.rigging.bodyframe import TRUNK_HALF_WIDTH, big_loops, big_mask, has_head, leg_pair
from engine.errors import RigError

SIDES = {"left": 1.0, "right": -1.0}
#: Adult proportions, as fractions of the height or of a limb (see the module docstring).
ANKLE_HEIGHT = 0.043
KNEE_ALONG = 0.52
HIP_ABOVE_CROTCH = 0.03
#: A foot is what stands on the floor (the lowest 6 % of the height) on its side, as far as it
#: joins, within that band, a patch passing this close under the ankle (fraction of the height,
#: along the floor): a cart's wheel or a prop beside the feet on the same side is no heel.
FLOOR_BAND = 0.06
FOOT_UNDER_ANKLE = 0.05
#: ... and, in a robe that reaches the floor (whose hem or train may join that patch), no
#: farther from the ankle along the floor than an adult's toes and heel, fractions of the
#: height ahead of it and behind it (foot length 0.15: Drillis and Contini's tables).
ROBED_TOE, ROBED_HEEL = 0.12, 0.05
ELBOW_ALONG = 0.56
HAND_ALONG = 0.245
#: Spine and chest joints, fractions of the way from the pelvis up to the neck.
SPINE_ALONG, CHEST_ALONG = 0.30, 0.55
#: Where the two leg sections end, the trunk's single section must appear within this fraction
#: of the height for that to be the crotch: a scan's genitals or a last gap between the thighs
#: delay it by a centimetre or two; a robe's hem, with its folds, for a tenth of the height.
MERGE_SPAN = 0.03
#: ... and be at most this many times the two legs' perimeters together: hips are about as
#: round as both thighs side by side, a skirt or robe that the legs disappear into flares wider.
FLARE = 1.3
#: Crotch height, fraction of the height, when a robe hides it (adult inseam: Winter's tables) ...
CROTCH_HEIGHT = 0.47
#: ... or when the legs merge below this: the stubbiest game characters' legs are a fifth of
#: their height, so a merge lower down is a sculpted robe's hem over the feet.
MIN_CROTCH = 0.2
#: Hip, knee and ankle joints this fraction of the height out from the midline when a robe to
#: the floor shows no legs (an adult's hip joints are a tenth of the height apart) ...
LEG_SPREAD = 0.05
#: ... the midline and the legs' depth those of the trunk's widest loop at this fraction of the
#: height (the chest, below T-posed arms).
ROBE_TRUNK = 0.7
#: The neck is the thinnest trunk section between these fractions of the height (an adult's) ...
NECK = (0.80, 0.95)
#: ... or from this fraction of the height above the shoulder joints, if that is lower (a chibi's
#: head is a third of its height) ...
NECK_ABOVE_SHOULDER = 0.05
#: ... that the head above is at least this much wider around than (a crown tapering above the
#: temples can be thinner than the neck) ...
HEAD_WIDER = 0.1
#: ... looking up to this fraction of the height.
CROWN = 0.99
#: Where an adult's shoulder is, ``(fraction of the height out from the midline, up from the
#: floor)``: where :func:`_arm` first aims the arm from the fingertip.
SHOULDER = (0.11, 0.81)
#: A shoulder is at least this fraction of the height out from the midline (an adult's 0.11,
#: a chibi's 0.1); one found nearer missed where the arm met the trunk.
MIN_SHOULDER = 0.05
#: An arm reaches at least this fraction of the height from its shoulder to its fingertip (an
#: adult's 0.44, a chibi's 0.26, a robe's sleeve 0.22); a shorter reach is a spike on an
#: elbow or a shoulder pad jutting out past an arm held down (libigl's knight: 0.05).
MIN_ARM = 0.12
#: The arm's own perimeter is the median of its sections' between 30 and 60 % of the way from
#: the fingertip that are at most this many times the thinnest there: an arm's vary less (wrist
#: to biceps), a shield or a sleeve's flare on the forearm is left out.
ARM_SPREAD = 2.0
#: Arm sweep (:func:`_armpit`): sections this fraction of the height apart ...
SWEEP_STEP = 0.01
#: ... whose centroid moves less than this from the last (an arm at 10 degrees from vertical
#: moves 0.06 per step; a jump is another part) ...
SWEEP_JUMP = 0.08
#: ... and is at most this many times the arm's median perimeter so far (the trunk is 3-5 times
#: an arm around; a fist or a sleeve's cuff 1.5 times the forearm) ...
ARM_MERGE = 2.0
#: ... over at least this many sections, else the side has no free arm.
MIN_SWEEP = 3
#: A trunk more than this many times the height around lies along the ground (:func:`_lying_trunk`).
LYING_GIRTH = 2.0
#: ... or whose centre drifts more than this fraction of the height from its waist to its chest.
LYING_DRIFT = 0.3
#: An arm with no free sections (fused to the body or a robe, or missing) hangs straight down
#: from :data:`SHOULDER`: upper arm, forearm and hand these fractions of the height long.
HANGING_ARM = (0.186, 0.146, 0.108)


def detect_joints(slicer, frame, guesses=None):
    """Joint positions of the humanoid in ``slicer`` standing in ``frame``.

    Parameters
    ----------
    slicer : engine.core.geometry.sections.Slicer
    frame : engine.core.rigging.bodyframe.BodyFrame
    guesses : engine.core.rigging.bodyframe.Guesses, optional
        Gets each arm that shows no free sections and so hangs by proportion
        (:data:`HANGING_ARM`) inside the body or robe it is fused to.

    Returns
    -------
    dict of str to (3,) float64 array
        Mesh-space points: ``pelvis`` (between the hips), ``spine``, ``chest``, ``neck``,
        ``head_top``, and per side (``left_``/``right_``) ``hip``, ``knee``, ``ankle``,
        ``heel``, ``toe``, ``shoulder``, ``elbow``, ``wrist``, ``fingertip``.

    Raises
    ------
    engine.errors.RigError
        ``rig_not_humanoid`` when the legs never merge into a trunk, or robed legs (placed by
        proportion) carry a trunk that drifts like an animal's body; ``rig_no_arms`` when an
        arm shows no free sections and no head tops the trunk, or the trunk lies along the
        ground (a four-legged animal's).
    """
    legs = _Legs(slicer, frame)
    joints = legs.joints()
    if guesses is not None and legs.robed:
        guesses.robed_legs = True
    H = frame.height
    trunk = _Trunk(slicer, frame, legs.mid)
    if legs.robed and _drifting_trunk(trunk, frame):
        raise RigError(f"no pair of legs shows, and what stands on up {np.round(frame.up, 3).tolist()} is no "
                       "upright trunk (it drifts like an animal's body from waist to chest): pass up= and "
                       "front= if that is not the character's up, or every joint with joints=",
                       code="rig_not_humanoid")
    pelvis_h = float(frame.coords(joints["left_hip"])[0, 1] + frame.coords(joints["right_hip"])[0, 1]) / 2
    joints["pelvis"] = 0.5 * (joints["left_hip"] + joints["right_hip"])
    humanoid = None     # whether arms may hang here: asked once, for the first arm not free
    for side, sign in SIDES.items():
        try:
            arm = _arm(slicer, frame, legs, sign, 0.3 * H)
        except _NoFreeArm as err:
            if humanoid is None:
                humanoid = has_head(slicer, frame.up) and not _lying_trunk(trunk, frame)
            if not humanoid:   # no humanoid's arms to hang
                raise RigError(f"{err}, and no head stands atop an upright trunk for arms to hang from: "
                               "a four-legged animal or another non-humanoid is refused; for a humanoid, are the "
                               "arms away from the body, and up and front right? pass up= and front=, or every "
                               "joint with joints=", code="rig_no_arms") from None
            arm = _hanging_arm(frame, trunk, legs.mid, sign)
            if guesses is not None:
                guesses.hanging_arms.add(side)
                guesses.lines.append(f"no free {side} arm ({err}): it hangs by proportion beside "
                                     "the trunk and does not swing in the walk")
        joints.update({f"{side}_{k}": v for k, v in arm.items()})
    shoulders = min(frame.coords(joints[f"{side}_shoulder"])[0, 1] for side in SIDES)
    neck_h = trunk.neck(min(NECK[0] * H, shoulders + NECK_ABOVE_SHOULDER * H), NECK[1] * H)
    joints["neck"] = trunk.centre(neck_h)
    joints["spine"] = trunk.centre(pelvis_h + SPINE_ALONG * (neck_h - pelvis_h))
    joints["chest"] = trunk.centre(pelvis_h + CHEST_ALONG * (neck_h - pelvis_h))
    joints["head_top"] = frame.point([legs.mid, H, frame.coords(joints["neck"])[0, 2]])
    return joints


class _Legs:
    """The leg sections: midline, crotch height and per-side leg centroids."""

    def __init__(self, slicer, frame):
        self.slicer, self.frame = slicer, frame
        H = frame.height
        shins = self.slicer.section(frame.up, frame.floor + 0.15 * H)
        pair = leg_pair(shins, H)
        chest = self.slicer.section(frame.up, frame.floor + ROBE_TRUNK * H)
        big = big_loops(chest, H)
        centre = chest.centroids[big[np.argmax(chest.lengths[big])]] if len(big) else self.slicer.V.mean(axis=0)
        self.mid, self.depth = frame.coords(centre)[0, [0, 2]]     # a robe's: its trunk's widest loop
        if pair is not None:
            self.mid = float(np.mean(frame.coords(shins.centroids[pair])[:, 0]))
        levels = H * np.arange(0.1, 0.7, 0.005)
        sections = [self._big(s, trunk_only=True, lengths=True)
                    for s in self.slicer.sections(frame.up, frame.floor + levels)]
        counts = np.array([len(q) for q, _ in sections])
        end = int(np.argmax(counts != 2)) if (counts != 2).any() else len(counts)
        if end == len(counts):
            raise RigError("no pair of legs that ends in a trunk below 70% of the height; pass up= if "
                           "the character does not stand on it", code="rig_not_humanoid")
        if end == 0:                                    # a robe to the floor: no legs to see
            self.top, self.crotch, self.robed = None, CROTCH_HEIGHT * H, True
            return
        self.top = levels[end - 1]                      # the last level showing both legs
        legs = sections[end - 1][1].sum()
        window = (levels >= levels[end]) & (levels <= levels[end] + MERGE_SPAN * H)
        trunk = window & (counts == 1) & np.array([ln.sum() <= FLARE * legs for _, ln in sections])
        if trunk.any() and levels[end] >= MIN_CROTCH * H:
            lo, hi = self.top, levels[end]
            for _ in range(10):
                m = 0.5 * (lo + hi)
                lo, hi = (m, hi) if len(self.loops(m, trunk_only=True)) == 2 else (lo, m)
            self.crotch, self.robed = 0.5 * (lo + hi), False
        else:                                           # a robe or skirt hides where the legs join
            self.crotch, self.robed = max(self.top, CROTCH_HEIGHT * H), True

    def loops(self, h, trunk_only=False):
        """Body coordinates ``(k,3)`` of the big loop centroids at height ``h`` (mesh units)."""
        return self._big(self.slicer.section(self.frame.up, self.frame.floor + h), trunk_only)

    def _big(self, s, trunk_only=False, lengths=False):
        """Body coordinates ``(k,3)`` of the big loop centroids of section ``s`` (and their
        perimeters ``(k,)`` if ``lengths``)."""
        big = big_mask(s, self.frame.height)
        q, ln = self.frame.coords(s.centroids[big]), s.lengths[big]
        if trunk_only:
            near = np.abs(q[:, 0] - self.mid) < TRUNK_HALF_WIDTH * self.frame.height
            q, ln = q[near], ln[near]
        return (q, ln) if lengths else q

    def leg(self, sign, h):
        """Body coordinates ``(3,)`` of the leg section on side ``sign`` at height ``h``, or at the
        last height showing both legs if ``h`` is above it (legs inside a robe); with no legs to
        see at all, :data:`LEG_SPREAD` out from the midline, as deep as the trunk at :data:`ROBE_TRUNK`
        (the robe's own sections may take in what it carries or leans on)."""
        if self.top is None:
            return np.array([self.mid + sign * LEG_SPREAD * self.frame.height, h, self.depth])
        q = self.loops(min(h, self.top), trunk_only=True)
        q = q[sign * (q[:, 0] - self.mid) > 0]
        if not len(q):
            raise RigError(f"no leg section at {h / self.frame.height:.0%} of the height: is the "
                           "character upright on the up axis? pass up= and front=", code="rig_not_humanoid")
        return q[np.argmin(np.abs(q[:, 0] - self.mid))]

    def joints(self):
        H, f = self.frame.height, self.frame
        q = f.coords(self.slicer.V)
        out = {}
        for side, sign in SIDES.items():
            hip_h = self.crotch + HIP_ABOVE_CROTCH * H
            ankle_h = ANKLE_HEIGHT * H
            knee_h = ankle_h + KNEE_ALONG * (hip_h - ankle_h)
            for name, h, sample in (("hip", hip_h, self.crotch - 0.03 * H), ("knee", knee_h, knee_h),
                                    ("ankle", ankle_h, 0.08 * H)):
                c = self.leg(sign, sample)
                out[f"{side}_{name}"] = f.point([c[0], h, c[2]])
            ankle = f.coords(out[f"{side}_ankle"])[0]
            foot = q[self._foot(q, sign, ankle)]
            toe, heel = foot[np.argmax(foot[:, 2])], foot[np.argmin(foot[:, 2])]
            if self.robed:
                toe, heel = (_reined(p, ankle, reach * H) for p, reach in ((toe, ROBED_TOE), (heel, ROBED_HEEL)))
            out[f"{side}_toe"] = f.point(toe * (1, 0, 1) + (0, ankle[1] * 0.5, 0))
            out[f"{side}_heel"] = f.point(heel * (1, 0, 1) + (0, ankle[1] * 0.5, 0))
        return out

    def _foot(self, q, sign, ankle):
        """Ids of the vertices of the foot on side ``sign`` (body coordinates ``q (n,3)``, the
        ankle's ``(3,)``): the floor band's patches (joined by edges within it) on that side that
        pass within :data:`FOOT_UNDER_ANKLE` of the ankle along the floor, else the nearest one."""
        H = self.frame.height
        band = np.flatnonzero((q[:, 1] < FLOOR_BAND * H) & (sign * (q[:, 0] - self.mid) > 0))
        if not len(band):
            raise RigError(f"nothing stands on the floor on the {'left' if sign > 0 else 'right'}: is the "
                           "character upright on the up axis? pass up= and front=", code="rig_not_humanoid")
        local = np.full(len(q), -1)
        local[band] = np.arange(len(band))
        a, b = local[self.slicer.a], local[self.slicer.b]
        inside = (a >= 0) & (b >= 0)
        graph = sp.coo_matrix((np.ones(inside.sum()), (a[inside], b[inside])), shape=(len(band),) * 2)
        _, patch = connected_components(graph, directed=False)
        away = np.hypot(q[band, 0] - ankle[0], q[band, 2] - ankle[2])
        nearest = np.full(patch.max() + 1, np.inf)
        np.minimum.at(nearest, patch, away)
        keep = nearest <= max(FOOT_UNDER_ANKLE * H, nearest.min())
        return band[keep[patch]]


def _reined(point, ankle, reach):
    """Body coordinates ``point (3,)`` brought along the floor within ``reach`` (mesh units) of
    ``ankle (3,)``."""
    along = point[[0, 2]] - ankle[[0, 2]]
    length = float(np.hypot(*along))
    if length <= reach:
        return point
    out = point.copy()
    out[[0, 2]] = ankle[[0, 2]] + along * (reach / length)
    return out


class _Trunk:
    """Sections of the trunk: the loop nearest the midline at a height."""

    def __init__(self, slicer, frame, mid):
        self.slicer, self.frame, self.mid = slicer, frame, mid

    def loops(self, heights):
        """The trunk loop nearest the midline at each height ``(k,)`` (mesh units): body
        coordinates of its centroid ``(k,3)`` and its perimeter ``(k,)``, in one pass."""
        heights = np.asarray(heights, dtype=np.float64)
        H, q, lengths = self.frame.height, [], []
        for h, s in zip(heights, self.slicer.sections(self.frame.up, self.frame.floor + heights)):
            big = big_mask(s, H)
            if not big.any():
                raise RigError(f"no trunk section at {h / H:.0%} of the height: is the character "
                               "upright on the up axis? pass up= and front=", code="rig_not_humanoid")
            c = self.frame.coords(s.centroids[big])
            k = np.argmin(np.abs(c[:, 0] - self.mid))
            q.append(c[k])
            lengths.append(s.lengths[big][k])
        return np.array(q), np.array(lengths)

    def centre(self, h):
        return self.frame.point(self.loops([h])[0][0] * (1, 0, 1) + (0, h, 0))

    def neck(self, lo, hi):
        """Height of the thinnest of 31 trunk sections between ``lo`` and ``hi`` (mesh units)
        that a section :data:`HEAD_WIDER` wider lies above, up to the crown (the head); the
        thinnest of all if none does. A crown narrower than the neck is not one."""
        H = self.frame.height
        levels = np.linspace(lo, hi, 31)
        lengths = self.loops(np.concatenate([levels, np.linspace(hi, CROWN * H, 6)[1:]]))[1]
        above = np.maximum.accumulate(lengths[::-1])[::-1]          # widest from each level up
        headed = lengths[:31] * (1 + HEAD_WIDER) < np.append(above[1:], 0)[:31]
        window = lengths[:31] if not headed.any() else np.where(headed, lengths[:31], np.inf)
        return float(levels[np.argmin(window)])


def _arm(slicer, frame, legs, sign, above):
    """Shoulder, elbow, wrist and fingertip of one arm (mesh-space points).

    The arm is first aimed from the fingertip at where adult proportions put the shoulder
    (:data:`SHOULDER`); if its sections do not hold along that line (a chibi's shoulders sit
    far lower), at the armpit found by :func:`_armpit`.
    """
    H = frame.height
    q = frame.coords(slicer.V)
    side = (sign * (q[:, 0] - legs.mid) > 0) & (q[:, 1] > above)
    if not side.any():
        raise _NoFreeArm("no arm found above the knees")
    tip = slicer.V[np.flatnonzero(side)[np.argmax(sign * q[side, 0])]]
    guess = frame.point([legs.mid + sign * SHOULDER[0] * H, SHOULDER[1] * H, 0.0])
    guess -= ((guess - tip) @ frame.front) * frame.front
    out = sign * (frame.left @ tip - legs.mid)
    try:
        return _arm_from(slicer, frame, tip, guess, out)
    except _NoFreeArm:
        return _arm_from(slicer, frame, tip, _armpit(slicer, frame, sign, tip, legs.mid), out)


def _arm_from(slicer, frame, tip, inner, out):
    """:func:`_arm` with the arm first aimed from ``tip (3,)`` at ``inner (3,)``; ``out`` is how
    far the tip lies out from the midline (mesh units)."""
    H = frame.height
    axis = (tip - inner) / np.linalg.norm(tip - inner)
    reach = np.linalg.norm(tip - inner)
    s = reach * np.arange(0.02, 1.3, 0.01)
    band = (s > 0.3 * reach) & (s < 0.8 * reach)           # the sections the axis is fitted to
    for k in range(3):
        last = k == 2                                       # only the last fit needs them all
        centres, lengths, off = _along(slicer, tip, axis, s if last else s[band], H)
        fit = (band if last else True) & ~off
        if fit.sum() < 3:
            raise _NoFreeArm("an arm's sections lose it halfway from the fingertip")
        c = centres[fit]
        axis = np.linalg.svd(c - c.mean(axis=0), full_matrices=False)[2][0]
        axis = axis if axis @ (tip - c.mean(axis=0)) > 0 else -axis
        tip_line = c.mean(axis=0) + ((tip - c.mean(axis=0)) @ axis) * axis
    mid_arm = lengths[(s > 0.3 * reach) & (s < 0.6 * reach) & ~off]
    if not len(mid_arm):
        raise _NoFreeArm("an arm's sections leave its line halfway from the fingertip")
    base = np.median(mid_arm[mid_arm <= ARM_SPREAD * mid_arm.min()])
    merged = np.flatnonzero((s > 0.5 * reach) & ((lengths > 1.8 * base) | off))
    if not len(merged):
        raise _NoFreeArm("an arm's section never meets the trunk")
    length = s[merged[0]] + base / (2 * np.pi)       # the joint is an arm radius inside the armpit
    shoulder = tip_line - length * axis
    if out - (tip - shoulder) @ frame.left * np.sign(out) < MIN_SHOULDER * H:
        raise _NoFreeArm("an arm's sections run on past the trunk's side")
    if np.linalg.norm(tip - shoulder) < MIN_ARM * H:
        raise _NoFreeArm("what reaches out on that side is too short for an arm (a spike or a pad)")
    distal = np.abs(s - HAND_ALONG * length) < 0.05 * length
    k = np.flatnonzero(distal)[np.argmin(lengths[distal])]
    wrist = centres[k]
    elbow = shoulder + ELBOW_ALONG * (wrist - shoulder)
    return {"shoulder": shoulder, "elbow": elbow, "wrist": wrist, "fingertip": tip}


def _armpit(slicer, frame, sign, tip, mid):
    """Where the arm meets the trunk, roughly: sections across the left axis from the fingertip
    inwards, :data:`SWEEP_STEP` of the height apart, follow the loop nearest the last one's
    centroid (from the first big enough to count, past the fingers) until it widens past
    :data:`ARM_MERGE` times the arm's median perimeter (the trunk) or jumps away; returns the
    last arm centroid ``(3,)``, with no guess of the shoulder's height."""
    H = frame.height
    normal = sign * frame.left
    depth = np.arange(SWEEP_STEP, max(2 * SWEEP_STEP, sign * (frame.coords(tip)[0, 0] - mid)), SWEEP_STEP) * H
    last, lengths = tip, []
    for sec in slicer.sections(normal, tip @ normal - depth):
        keep = big_mask(sec, H)                           # fingers are too small to follow
        c, ln = sec.centroids[keep], sec.lengths[keep]
        if not len(c):
            if lengths:
                break
            continue
        k = np.argmin(np.linalg.norm(c - last, axis=1))
        if np.linalg.norm(c[k] - last) > SWEEP_JUMP * H or (lengths and ln[k] > ARM_MERGE * np.median(lengths)):
            break
        last = c[k]
        lengths.append(ln[k])
    if len(lengths) < MIN_SWEEP:
        raise _NoFreeArm("no arm reaches out from the trunk on one side")
    return last


class _NoFreeArm(Exception):
    """Why an arm's sections show no free arm; :func:`detect_joints` then hangs it by proportion."""


def _lying_trunk(trunk, frame):
    """Whether the trunk lies along the ground: its loop at some of 0.5, 0.6, 0.7 of the height
    is more than :data:`LYING_GIRTH` times the height around (a cow's and an elephant's body:
    2.5 to 3.4; a robed figure's, with the cart it pushes, 1.3; a chibi's 1.7 to 2.0), or it
    drifts (:func:`_drifting_trunk`)."""
    girths = trunk.loops(frame.height * np.array([0.5, 0.6, 0.7]))[1]
    return bool((girths > LYING_GIRTH * frame.height).any()) or _drifting_trunk(trunk, frame)


def _drifting_trunk(trunk, frame):
    """Whether the trunk's loops' centres from 0.5 to 0.8 of the height drift more than
    :data:`LYING_DRIFT` of it sideways or back to front: a horse taken upright along a slanted
    axis, from its rump to its neck (0.8), Spot the cow taken as a robe on +Y (0.37); standing
    humans, robed, chibi, segmented or with arms fused to the body drift 0.1 at most."""
    try:
        centres = trunk.loops(frame.height * np.array([0.5, 0.6, 0.7, 0.8]))[0]
    except RigError:    # no trunk loop at some height: nothing to drift
        return False
    return float(np.ptp(centres[:, [0, 2]], axis=0).max()) > LYING_DRIFT * frame.height


def _hanging_arm(frame, trunk, mid, sign):
    """An arm hanging straight down from :data:`SHOULDER` (``mid`` the midline's left
    coordinate, the shoulder as deep as the trunk there), its segments :data:`HANGING_ARM`."""
    H = frame.height
    depth = trunk.loops([SHOULDER[1] * H])[0][0, 2]
    drops = np.cumsum(HANGING_ARM) * H
    points = [frame.point([mid + sign * SHOULDER[0] * H, SHOULDER[1] * H - drop, depth]) for drop in (0.0, *drops)]
    return dict(zip(("shoulder", "elbow", "wrist", "fingertip"), points))


def _along(slicer, tip, axis, s, H):
    """Sections across ``axis`` at distances ``s (k,)`` behind ``tip``: the loop nearest the
    axis line in each, as ``(centroids (k,3), lengths (k,), off (k,) bool)``; ``off`` marks
    sections whose nearest loop is more than 8 % of the height from the line (the trunk)."""
    centres, lengths, off = [], [], []
    for sec in slicer.sections(axis, tip @ axis - s):
        keep = big_mask(sec, H, small=0.01)
        c, ln = sec.centroids[keep], sec.lengths[keep]
        rel = c - tip
        dist = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
        k = int(np.argmin(dist)) if len(dist) else None
        centres.append(c[k] if k is not None else tip)
        lengths.append(ln[k] if k is not None else 0.0)
        off.append(k is None or dist[k] > 0.08 * H)
    return np.array(centres), np.array(lengths), np.array(off)
