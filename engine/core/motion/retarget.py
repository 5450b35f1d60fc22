"""Retargeting: a motion clip played on a rigged character through its handles, with no bones.

Each handle of :func:`engine.core.rigging.humanoid.rig_humanoid` follows one clip joint
(:data:`HANDLES`: the thigh the clip's hip, the shin its knee, ...). The joint's world rotation
relative to its rest pose, ``Q(t) Q_rest^T``, is carried into the character's frame and applied
after a rest alignment ``A`` of the handle's bone::

    D(t) = G_t Q(t) Q_rest^T G_rest^T A

``G_rest`` and ``G_t`` take the clip's axes to the character's: up onto ``rig.frame.up``, the
clip's facing (across its hips, at rest and at the first frame) onto ``rig.frame.front`` (a
rest pose lying on its side takes its up from its spine, :func:`_rest_up`; a Z-up BVH stands
on its spine's axis, :func:`engine.core.motion.clips.standing_up`); ``A``
is the least rotation taking the character's rest bone (proximal to distal joint) onto the
clip's rest bone, so a clip whose rest pose has the arms down lowers a T-pose's arms (trunk
handles: ``A = I``). A handle whose joint the clip lacks turns with its parent. The rotations
are composed down the chain from the pelvis on the character's own rest joints (forward
kinematics: each joint hangs from its parent's by the parent's rotation), so the character
keeps its bone lengths; the pelvis travels as the clip's root, scaled by the ratio of the legs
(hip to ankle at rest), its height taken above the clip's ground, but over a step's stance only
as far as the character's own legs carry it (:meth:`_Plan._stepped`). A handle does not turn
about its joint alone: the free zone between it and its parent (from one rigid core to the
other, :func:`_zones`) bends as a circular arc of its rest length (:func:`_arc_offset`), as the
Laplacian's surface would; two pieces folding about the joint bring the cores closer and crush
the inner side (SMPL, Poser walk: elbows 0.49 -> 0.34 strain, knees 0.35 -> 0.29). And a
handle bends and twists relative to its parent at most what its zone carries within the strain
limit (``length / radius`` of the zone's arc, :meth:`_Zone.bend_limit`), softly, so the limited
joint still rises and falls with the clip's.

The tube's limits are a model: after a clip is solved, a handle whose zone (the edges nearest
its joint) strains over the limit in some frames keeps less of its turn there, smoothly
(:data:`EASE_PASSES`, :func:`_eases`; at least :data:`EASE_LEAST` of it, knees never: the
clip's knee bend is what a walk reads as), and those frames are solved again.

Feet in contact are held: a foot is in contact while the clip's ankle is within
:data:`~engine.core.motion.footing.CONTACT_HEIGHT` leg lengths of the clip's ground there and
moves slower than :data:`~engine.core.motion.footing.CONTACT_SPEED` leg lengths a second. While
it is, the foot handle keeps the transform it had when the contact began, the leg reaches it by
two-bone inverse kinematics in the knee's own plane (the pelvis lowered where a straight leg
would not reach), and on release the foot eases back onto the clip's over :data:`RELEASE`
seconds. The whole body rises so that the feet's undersides stand on the character's floor
(:meth:`_Plan._lift`), and a foot off the ground that still sinks under it turns to clear it
(:meth:`_Plan._clear`); a body laid on the ground (a roll, a fall) rises above it
(:meth:`_Plan._above_floor`). Every frame then deforms in direct mode
(:meth:`engine.core.deformation.deformer.Deformer.deform`, warm-started refinement); the volume
is kept after, the strain limited first (:meth:`~engine.core.deformation.deformer.Deformer.limit_strain`,
:meth:`~engine.core.deformation.deformer.Deformer.keep_volume`).
"""

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import maximum_filter1d, minimum_filter1d, uniform_filter1d
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from engine.core import checks
from engine.core.motion import footing, walkmetrics
from engine.core.motion.animation import DEFAULT_FPS, OFFLINE_REFINE, check_cancel, frame_refine, strain_limited
from engine.core.motion.clips import REQUIRED_JOINTS, TRUNK_JOINTS, joint_map
from engine.core.deformation.deformer import MAX_REFINE, WarmStart
from engine.core.deformation.cores import each, worth_splitting
from engine.core.deformation.quality import EdgeLengths
from engine.core.motion.gait import Walk, sole_vertex
from engine.core.poses.transforms import rotation_between
from engine.core.rigging.joints import SIDES
from engine.errors import ArgumentError, ClipError

_TRUNK = {"pelvis": ("pelvis", "spine", None, ("pelvis",)),
          "chest": ("spine", "neck", "pelvis", ("chest", "spine")),
          "head": ("neck", "head_top", "chest", ("head", "neck"))}
_LIMBS = {"thigh": ("hip", "knee", "pelvis", "hip"), "shin": ("knee", "ankle", "thigh", "knee"),
          "foot": ("ankle", "toe", "shin", "ankle"), "upper_arm": ("shoulder", "elbow", "chest", "shoulder"),
          "forearm": ("elbow", "wrist", "upper_arm", "elbow"), "hand": ("wrist", "fingertip", "forearm", "wrist")}
#: Handles a clip drives: ``handle -> (proximal joint, distal joint, parent handle, clip
#: joints)``; the handle turns with the first of its clip joints the clip maps (its parent
#: handle's rotation when none), about its proximal joint; limbs once per side.
HANDLES = {**_TRUNK, **{f"{side}_{part}": (f"{side}_{a}", f"{side}_{b}", parent if parent in _TRUNK else f"{side}_{parent}",
                                           (f"{side}_{joint}",))
                        for side in SIDES for part, (a, b, parent, joint) in _LIMBS.items()}}
#: An arm's handles, shoulder to hand.
ARM_PARTS = ("upper_arm", "forearm", "hand")
#: Handles a deformer must have for a retarget: the root and the legs.
REQUIRED_HANDLES = ("pelvis",) + tuple(f"{side}_{part}" for side in SIDES for part in ("thigh", "shin", "foot"))
#: Least angle of an upper arm from hanging straight down, degrees: closer in, the Laplacian
#: crushes the armpit (SMPL, Poser walk at 24 fps, largest strain at the shoulder: 0.62 at 30
#: degrees, 0.46 at 40, below the pelvis' 0.47; walkposes holds arms at 50). Every degree more
#: moves a hanging arm off the clip: Michelle's idle, hands off her own skinning by 0.15 of her
#: height at 30, 0.27 at 50.
ARM_HANG_DEG = 40.0
#: Share of the strain limit a zone's bend may take: a zone bends at most ``BEND_SHARE *
#: STRAIN_LIMIT * length / radius`` (softly, :func:`_soft_limit`). At 0.85 the CMU walks'
#: deep knees (up to 130 degrees) came out at half the clip's and their correlation with the
#: clip's at 0.77-0.79; at 1.0 it is 0.81-0.95 on the four BVH clips on SMPL and the Mannequin,
#: their largest strain within -0.24..+0.03 of what it was (1.3: correlation 0.87-0.97, the
#: Mannequin's walk strain 0.47 -> 0.89).
BEND_SHARE = 1.0
#: ... but for the zones in :data:`BEND_SHARES` (handle part -> share). The hip's and the
#: shoulder's zones are no free tubes: the hip's meets the crotch and the other thigh, the
#: shoulder's the armpit and the chest, so they carry less than the tube's arc (the four BVH
#: clips, 2026-12-24: SMPL's largest strain 0.42/0.45/0.57/0.54 -> 0.35/0.40/0.45/0.47, the
#: Mannequin's 0.36/0.40/0.59/0.57 -> 0.37/0.40/0.56/0.56, knee correlations unchanged within
#: 0.01 or up; the skinned clips' distance from their LBS 1-3 % more). The elbow's at 0.7 as
#: well took the Mannequin's run to 0.35, but its synthetic 150-degree bend to 55 degrees on
#: the surface instead of 69. The knee's at 0.9, since strained joints are eased but knees
#: (:data:`EASE_PASSES`): the runs' knees 0.306/0.305 -> 0.299/0.296, the walks 0.290/0.298
#: -> 0.290/0.295, the crouched CMU clips' knee correlation 0.84-0.86 -> 0.81-0.84.
BEND_SHARES = {"thigh": 0.7, "upper_arm": 0.7, "shin": 0.9}
#: A clip played through the handles is measured, and where the edges about a handle's joint
#: strain over the limit in a frame, the handle keeps less of its turn from its parent there
#: (:func:`_eases`) and those frames are solved again, each from its own last result, at most
#: this many times; the least strained run is kept. The zones' bend limits come from a tube's
#: arc, and the surface strains more where its handles' soft rims meet the free zone (the
#: elbow's outside stretched 1.35-1.41 at half its limit in the BVH walks). 2026-12-24, the
#: four BVH clips (walk, run, CMU 131_01 and 131_03): SMPL 0.353/0.399/0.450/0.467 ->
#: 0.290/0.299/0.463/0.361, the Mannequin 0.366/0.395/0.556/0.556 -> 0.295/0.296/0.460/0.421
#: (with the knee's bend share 0.9), knee correlations 0.81-0.94; a third and fourth pass
#: took Michelle's dance (strained all along) under 24 frames a second.
EASE_PASSES = 2
#: A pass that leaves the clip more than this many times as strained as the best run before it
#: ends the easing, its further passes easing from there: Michelle's dance strains 0.51 played,
#: 0.96 and 0.91 eased (its job 1.5 times as long for nothing), where her Poser walk's first
#: 1.4 s go 0.85, 0.86, then 0.74 (settled 0.50), and the shared clips' passes each strain less.
EASE_DIVERGED = 1.25
#: An eased handle keeps the share of its turn that would bring its zone to this fraction of
#: the strain limit, if the strain grew as the turn (0.95 left the walks at 0.300 and 0.307) ...
EASE_TARGET = 0.9
#: ... but at least this share, over all passes.
EASE_LEAST = 0.5
#: Refinement iterations of a frame solved again (from its own earlier result, close by).
EASE_REFINE = 1
#: Refinement iterations a frame whose strain spikes gets again, from its own result.
SETTLE_REFINE = 4
#: A frame's strain spikes when it is over the limit and this much over the lower of the
#: frames either side of it.
SPIKE = 0.05
#: Bytes a retarget job holds per vertex coordinate and frame, at most: its frames (float32),
#: the frames each easing pass solves again as they were (to go back to the least strained
#: run), and the refinement's quaternions (float32, 4 a vertex: half floats took 1 ms a frame
#: to convert, a quarter of their entries being subnormal in half precision).
JOB_BYTES_PER_COORDINATE = 4 * (1 + EASE_PASSES) + 4 * 4 / 3
#: Share of a retarget's progress its first pass reports ...
FIRST_PASS_SHARE = 0.8
#: ... the easing passes up to this share, the settling of spiking frames up to the next (the
#: progress only rises: the settling had reported the first pass's share after the easing) ...
SETTLE_SHARE = 0.95
#: ... and keeping the volume the rest.
VOLUME_SHARE = 0.98
#: Handles never eased: knees keep the clip's bend (eased too, the crouching CMU clips' knee
#: correlation fell to 0.79-0.80).
UNEASED = ("shin",)
#: A foot's rest bone (ankle to toe) whose level part is under this share of it points down,
#: not forward, and does not align the foot (:meth:`_Plan._alignment`).
FLAT_FOOT = 0.25
#: A zone's twist limit over its bend limit: shear stretches diagonal edges by half the shear,
#: so 2 in theory; measured (SMPL, 60 degrees, thigh and forearm) the twist strains 1.2 to 1.3
#: times the theory.
TWIST_REACH = 1.5
#: A handle whose bone turns off its parent's by more than this at rest (degrees; a foot off
#: the shin) meets it at a corner, not along a tube: it turns about its joint, with no arc.
ZONE_TURN_DEG = 45.0
#: Seconds either side of a frame over which the body's speed between stances is matched to
#: its legs' stride.
STEP_WINDOW = 0.5
#: A clip whose root rotation turns its hips and spine this much (median, degrees) from where its
#: joints put them gives the pelvis the turn of its hips' and spine's frame instead.
PELVIS_SPIN_DEG = 30.0
#: A frame in which some handle turns more than this (degrees) from the frame before starts
#: cold: a warm start carries the last frame's detail, and across such a jump (a CMU capture's
#: T-posed first frame to its walk, 160 degrees at the hand) its few iterations left folds that
#: every later frame inherited (an outside CMU walk on the Mannequin: strain 0.78, 0.30 with that frame cold).
COLD_TURN_DEG = 60.0
#: Seconds over which a released foot eases from where it was held back onto the clip's path.
RELEASE = 0.15
#: A held leg is straightened to at most this fraction of its length (a fully straight leg
#: has no knee plane), or to its rest straightness where that is more, up to
#: :data:`STRAIGHTEST`: held at 0.998, the Mannequin's straight rest legs bent their knees 7
#: degrees in every stance, and its rest pose played as a clip stretched the legs' edges
#: (mean stretch 1.0029 against its skinning's 1.0023 on an elbow bend; 1.0019 against 1.0000
#: before the elbow moves).
REACH = 0.998
STRAIGHTEST = 0.9999
#: Passes of the held legs' inverse kinematics (their bones' arcs change with the bend).
IK_PASSES = 6
#: A clip whose trunk, in the share :data:`UPRIGHT_SHARE` of its frames where it stands
#: straightest, lies more than :data:`UPRIGHT_DEG` degrees off its up is no humanoid's
#: (:func:`_check_upright`; humanoid clips reach 1-20 degrees there, a death and a roll too).
UPRIGHT_DEG = 50.0
UPRIGHT_SHARE = 0.05
#: Share of a foot's height, from its lowest point, that counts as its underside (:func:`_undersides`).
UNDERSIDE = 0.3
#: Degrees a foot off the ground may turn about its own left axis to clear the floor (:meth:`_Plan._clear`).
FOOT_TURN_MOST = 15
#: Points of each handle (at most this many, every so many of its vertices) that find its lowest
#: in a frame, and the seconds either side over which a rise of the body is spread
#: (:meth:`_Plan._above_floor`, :meth:`_Plan._lift`).
BODY_POINTS = 200
RAISE_SECONDS = 0.1
#: A held leg shorter than its foot by more than this fraction of its length is reported.
UNREACHED = 0.01


@dataclass
class Retargeted(Walk):
    """A retargeted clip: a :class:`~engine.core.motion.gait.Walk` (frames, ``stance (N,2)``, the soles'
    ``targets``/``points (N,2,3)``, strain and slide) plus how it read the clip.

    ``scale`` is the character's leg over the clip's (mesh units per clip unit); ``mapping``
    ``{rig joint: clip joint}``; ``knee_angles (N,2)`` the (left, right) knee flexion of the
    deformed surface and ``clip_knee_angles (N,2)`` the clip's own, degrees relative to rest;
    ``knee_correlation`` the smaller of the two legs' Pearson correlations between them (None
    when a knee never bends); ``knee_flexion`` the largest surface knee flexion; ``warnings``
    what a user should check (strain over the limit, joints the clip lacks, a held foot out of
    its leg's reach).
    """

    scale: float = 1.0
    mapping: dict = None
    knee_angles: np.ndarray = None
    clip_knee_angles: np.ndarray = None
    knee_correlation: float = None

    def facts(self):
        """:meth:`Walk.facts` plus ``knee_correlation`` and ``scale``."""
        return {**super().facts(), "knee_correlation": self.knee_correlation, "scale": self.scale}


def retarget(deformer, rig, clip, in_place=False, fps=None, start=None, end=None, refine=OFFLINE_REFINE,
             volume=True, map=None, progress=None, cancel=None):
    """Play a motion clip on a character through its humanoid handles.

    Parameters
    ----------
    deformer : engine.core.deformation.deformer.Deformer
        Built on the rig's handles (at least :data:`REQUIRED_HANDLES`; handles outside
        :data:`HANDLES` stay at rest).
    rig : engine.core.rigging.humanoid.HumanoidRig
        Its ``frame`` (up, front, left), rest ``joints`` and ``leg_length`` are used.
    clip : engine.core.motion.clips.Clip
        Mapping at least :data:`engine.core.motion.clips.REQUIRED_JOINTS` (root and legs).
    in_place : bool
        Remove the root's travel across the ground (held feet then slide back with it, as on a
        treadmill, and ``max_foot_slide`` is measured relative to that belt).
    fps, start, end : float, optional
        Output rate (default :data:`~engine.core.motion.animation.DEFAULT_FPS`) and the part of the clip
        to play, seconds (:meth:`engine.core.motion.clips.Clip.resampled`).
    refine : int
        Refinement iterations of every frame, as for :class:`engine.core.motion.animation.Driver`;
        refined, a frame a few edges leave past the strain limit is strain-limited before the
        volume is kept (:func:`engine.core.motion.animation.strain_limited`; the volume keeper
        takes no edge past the limit again).
    volume : bool
        Keep the enclosed volume (an open mesh's holes capped; on by default, unlike a walk's):
        the frames are solved, eased and settled without it, then each is moved along its
        normals to the rest volume (:meth:`engine.core.deformation.deformer.Deformer.keep_volume`),
        so it costs one correction a frame and no solve. Kept inside every solve instead, as
        a walk keeps it, Michelle's dance played at 10 frames a second against 19 and
        stretched more (p99.9 1.437 against 1.400; two runs side by side on the 2 cores).
    map : dict of str to str, optional
        ``{clip joint: rig joint}`` overrides of the name conventions
        (:func:`engine.core.motion.clips.joint_map`).
    progress : callable(fraction, frame, message), optional
    cancel : callable or threading.Event, optional
        Checked every frame; when set, raises :class:`engine.errors.Cancelled`.

    Returns
    -------
    Retargeted
    """
    return prepare(deformer, rig, clip, in_place, fps, start, end, refine, volume, map)(progress, cancel)


def prepare(deformer, rig, clip, in_place=False, fps=None, start=None, end=None, refine=OFFLINE_REFINE,
            volume=True, map=None):
    """Check everything and plan every frame's handle transforms as :func:`retarget` would, then
    return ``run(progress, cancel) -> Retargeted`` (the deforming part).

    Raises
    ------
    engine.errors.ClipError
        ``clip_unmapped`` when the clip lacks the root or a leg joint; ``clip_not_humanoid``
        when its trunk never stands (:func:`_check_upright`); ``clip_bad_map``,
        ``clip_bad_range`` as for :func:`engine.core.motion.clips.joint_map` and
        :meth:`engine.core.motion.clips.Clip.resampled`.
    engine.errors.ArgumentError
        ``unknown_handle`` for a deformer without a required handle; ``bad_refine``.
    """
    refine = checks.scalar(refine, "refine", ArgumentError, "bad_refine", integer=True, minimum=0, maximum=MAX_REFINE)
    names = deformer.handle_names
    missing = [h for h in REQUIRED_HANDLES if h not in names]
    if missing:
        raise ArgumentError(f"a retarget needs the humanoid handles {missing}; the mesh has {sorted(names)} "
                            "(rig it first: rig_humanoid / rig.humanoid)", code="unknown_handle")
    mapping = joint_map(clip, map)
    named = clip.names
    clip = clip.resampled(DEFAULT_FPS if fps is None else fps, start, end)
    clip, mapping, rigid = _rigid_legs(clip, mapping, rig)
    lacking = [j for j in REQUIRED_JOINTS if j not in mapping]
    if lacking:
        raise ClipError(f"the clip's joints {named} give no {lacking}: name them with "
                        "map={clip joint: rig joint}", code="clip_unmapped")
    _check_hips(clip, mapping)
    _check_upright(clip, mapping)
    clip, notes = _off_the_treadmill(clip, mapping, in_place)   # the clip's own warnings, for any plan
    by_name = {h.name: h for h in deformer.handles}
    plan = _Plan(rig, clip, mapping, bool(in_place), _zones(by_name, deformer.mesh, rig.joints, deformer.shells.glue),
                 _undersides(by_name, deformer.mesh.vertices, rig.frame.up, rig.joints),
                 _body_points(by_name, deformer.mesh.vertices))
    if rigid:
        notes.append("the clip's legs are single bones (no knee or ankle joint): each leg turns "
                             "whole about its hip, the knees straight")
    soles = [sole_vertex(deformer.mesh.vertices, by_name[f"{side}_foot"], rig.frame.up) for side in SIDES]
    driven = [h for h in HANDLES if h in names]
    columns = [plan.order.index(h) for h in driven]   # each driven handle's column of plan.maps

    zone_strains = _ZoneStrains(deformer.mesh, rig.joints, driven)

    def solve(frames, rotations, report, cancel):
        """Deform every frame into ``frames (N,n,3)`` by ``plan``, from the clip's start cold
        (and any frame a handle turns :data:`COLD_TURN_DEG` into) and warm-started from each
        frame before (the refinement's quaternions go to ``rotations (N,n,4)``); ``report(f)``
        after frame ``f``."""
        warm = WarmStart(restart=True)
        jumps = _turns(plan.maps[:, columns]) > COLD_TURN_DEG
        for f in range(clip.frames):
            check_cancel(cancel, f"cancelled at frame {f} of {clip.frames}")
            if jumps[f]:
                warm.clear(keep_budget=True)
            transforms = dict(zip(driven, plan.maps[f, columns]))
            frames[f] = deformer.deform(transforms, refine=frame_refine(f, refine, cold=f == 0 or jumps[f]), warm=warm)
            if refine:
                rotations[f] = warm.last[1]
            report(f)

    def solve_again(plan, before, frames, rotations, chosen, again, report, cancel):
        """The frames ``chosen`` of ``frames`` solved by ``plan`` again, each warm from its own
        result (and ``rotations``) as the plan ``before`` had them, ``again`` iterations: they
        are independent, so they go two at a time on two cores (:func:`engine.core.deformation.cores.each`);
        ``report(count)`` as they are done."""
        def one(f):
            check_cancel(cancel, f"cancelled at frame {f} of {clip.frames}")
            warm = deformer.warm_start(frames[f], rotations[f], dict(zip(driven, before.maps[f, columns])),
                                       restart=True) if refine else WarmStart(restart=True)
            frames[f] = deformer.deform(dict(zip(driven, plan.maps[f, columns])), refine=again, warm=warm)
            if refine:
                rotations[f] = warm.last[1]

        each(chosen, one, report, split=worth_splitting(deformer.mesh.n_vertices))

    def settle(plan, frames, rotations, strains, progress, cancel):
        """``strains`` after each frame whose strain spikes over the limit (:func:`_spikes`)
        is refined :data:`SETTLE_REFINE` more iterations from its own result, kept where it
        strains less: a warm start's few iterations do not always settle a frame that moves
        fast (Michelle's swinging heel in the Poser walk: 0.74 at two a frame, 0.29 at six).
        Run on the kept run, after the easing: settled before it, the strains it eases by
        changed its choices (an outside clip's knee correlation 0.87 -> 0.70)."""
        spiking = np.flatnonzero(_spikes(strains[:, -1]))
        strains = strains.copy()
        for done, f in enumerate(spiking):
            if progress is not None:
                progress(SETTLE_SHARE + (VOLUME_SHARE - SETTLE_SHARE) * done / len(spiking), f,
                         f"settling strained frames: {done + 1}/{len(spiking)}")
            was, turned = frames[f].copy(), rotations[f].copy()
            solve_again(plan, plan, frames, rotations, [f], SETTLE_REFINE, None, cancel)
            settled = zone_strains(frames[f:f + 1])[0]
            if settled[-1] < strains[f, -1]:
                strains[f] = settled
            else:
                frames[f], rotations[f] = was, turned
        return strains

    def run(progress=None, cancel=None):
        N, n = clip.frames, deformer.mesh.n_vertices
        frames = np.empty((N, n, 3), dtype=np.float32)
        # the refinement's quaternions, a warm start for frames solved again (single floats: a start)
        rotations = np.empty((N, n, 4) if refine else (0, n, 4), dtype=np.float32)

        def first(f):
            if progress is not None:
                progress(FIRST_PASS_SHARE * (f + 1) / N, f, f"frame {f + 1}/{N}")

        solve(frames, rotations, first, cancel)
        current, eases = plan, {}
        strains = zone_strains(frames)
        runs = [(plan, strains)]    # every pass's plan and strains
        undo = []                                # per pass: the frames it solved again, as they were
        for k in range(EASE_PASSES):
            more = _eases(strains, zone_strains.names)
            if not more:
                break
            eases = {name: np.maximum(eases.get(name, 1.0) * more.get(name, 1.0), EASE_LEAST)
                     for name in set(eases) | set(more)}
            eased = _Plan(rig, clip, mapping, bool(in_place), plan.zones, plan.undersides, plan.body, eases)
            # every frame whose handles moved (an eased contact's start moves its held foot throughout)
            todo = np.abs(eased.maps - current.maps).max(axis=(1, 2, 3)) > 1e-9 * rig.frame.height
            undo.append((todo, frames[todo]))    # a copy: boolean indexing
            chosen = np.flatnonzero(todo)

            def eased_progress(count, k=k, chosen=chosen):
                if progress is not None:
                    share = FIRST_PASS_SHARE + (SETTLE_SHARE - FIRST_PASS_SHARE) * (k + count / len(chosen)) / EASE_PASSES
                    progress(share, int(chosen[count - 1]), f"easing strained joints, pass {k + 1}: "
                                                            f"frame {count}/{len(chosen)}")

            solve_again(eased, current, frames, rotations, chosen, min(refine, EASE_REFINE), eased_progress, cancel)
            current, strains = eased, strains.copy()
            strains[todo] = zone_strains(frames[todo])     # the other frames are as they were
            runs.append((eased, strains))
            if strains[:, -1].max() > EASE_DIVERGED * min(measured[:, -1].max() for _, measured in runs[:-1]):
                break      # easing made it far worse, and a further pass would ease from there
        best = int(np.argmin([measured[:, -1].max() for _, measured in runs]))
        for todo, was in reversed(undo[best:]):   # back to the least strained run
            frames[todo] = was
        plan_used, measured = runs[best]
        if refine:    # after the easing, so its choices stay the strains' of two iterations a frame
            measured = settle(plan_used, frames, rotations, measured, progress, cancel)
            # then the strain limited, before the volume, which takes no edge past the limit again
            changed = strain_limited(deformer, frames, walkmetrics.STRAIN_LIMIT, cancel, worst=measured[:, -1])
            if changed.any() and not volume:
                measured[changed] = zone_strains(frames[changed])
        if volume:
            def kept(count):
                if progress is not None:
                    progress(VOLUME_SHARE + (1 - VOLUME_SHARE) * count / N, count - 1,
                             f"keeping the volume: frame {count}/{N}")

            deformer.keep_volumes(frames, lambda: check_cancel(cancel, "cancelled keeping the volume"), kept)
            measured = zone_strains(frames)
        if progress is not None:
            progress(1.0, N - 1, f"{N} frames")
        rest = deformer.mesh.vertices[soles]
        feet = [plan_used.order.index(f"{side}_foot") for side in SIDES]
        M = plan_used.maps[:, feet]
        targets = np.einsum("nfij,fj->nfi", M[..., :3, :3], rest) + M[..., :3, 3]
        result = Retargeted(frames, clip.fps, clip.times, targets, frames[:, soles].astype(np.float64), "direct",
                            handles=driven, stance=plan_used.contact, leg_length=rig.leg_length,
                            scale=plan_used.scale, mapping=mapping, warnings=plan_used.warnings + notes)
        return _assessed(result, deformer.mesh, rig, clip, mapping, measured[:, -1], zone_strains.edges)

    return run


def _undersides(handles, vertices, up, joints):
    """``{side: (points (k,3), rest)}``: each foot handle's underside (its vertices within
    :data:`UNDERSIDE` of the foot's height of its lowest, where a turned foot touches the floor)
    from the ankle joint, and the height its lowest stands at in the rest pose."""
    out = {}
    for side in SIDES:
        P = vertices[handles[f"{side}_foot"].vertices]
        h = P @ up
        out[side] = P[h <= h.min() + UNDERSIDE * max(np.ptp(h), 1e-300)] - joints[f"{side}_ankle"], float(h.min())
    return out


def _lowest(R, origin, points, up):
    """``(...)`` height along ``up (3,)`` of the lowest of ``points (k,3)`` turned by
    ``R (...,3,3)`` and moved by ``origin (...,3)``."""
    return origin @ up + (points @ np.swapaxes(R, -1, -2) @ up).min(axis=-1)


def _spread_width(fps):
    """Frames of a window of :data:`RAISE_SECONDS` either side of a frame, at ``fps``."""
    return 2 * max(int(round(RAISE_SECONDS * fps)), 1) + 1


def _body_points(handles, vertices):
    """``{handle: (k,3)}`` rest points of every driven handle but the feet (whose undersides
    :func:`_undersides` gives), at most about :data:`BODY_POINTS` of each."""
    return {name: vertices[h.vertices[::max(1, len(h.vertices) // BODY_POINTS)]]
            for name, h in handles.items() if name in HANDLES and not name.endswith("_foot")}


def _turns(maps):
    """``(N,)`` degrees: the most that any handle of ``maps (N,h,4,4)`` turns from the frame
    before (0 for the first)."""
    R = maps[:, :, :3, :3]
    relative = np.einsum("nhji,nhjk->nhik", R[:-1], R[1:])      # R_{f-1}^T R_f
    cosine = np.clip((np.trace(relative, axis1=2, axis2=3) - 1.0) / 2.0, -1.0, 1.0)
    return np.r_[0.0, np.degrees(np.arccos(cosine)).max(axis=1)] if len(maps) > 1 else np.zeros(len(maps))


def _off_the_treadmill(clip, mapping, in_place):
    """``(clip, notes)``: an in-place take (:func:`engine.core.motion.footing.treadmill`) moved
    along as its planted feet carry it, so they are held, with a note that says so; any other
    clip as it is."""
    k = {j: clip.names.index(c) for j, c in mapping.items()}
    X = clip.positions
    root, ankles = _root_and_ankles(X, k)
    up = clip.up / np.linalg.norm(clip.up)
    leg = clip_leg(clip, k)
    travel = footing.treadmill(ankles, root, up, leg, clip.fps)
    if travel is None:
        return clip, []
    speed = np.linalg.norm(travel[-1] - travel[0]) / max(clip.duration, 1e-300) / leg
    kept = "the body is kept in place" if in_place else "in_place=True keeps the body in place"
    return replace(clip, positions=X + travel[:, None, :]), [
        f"the clip walks in place (its feet slide back {speed:.2f} legs a second as they touch the ground): it "
        f"travels as its feet carry it, so that they can be held; {kept}"]


def _root_and_ankles(X, k):
    """``(root (N,3), ankles (N,2,3))`` of the clip's positions ``X (N,J,3)`` (rig joint ->
    index ``k``): the root between the hips, the ankles left then right."""
    root = 0.5 * (X[:, k["left_hip"]] + X[:, k["right_hip"]])
    return root, np.stack([X[:, k[f"{s}_ankle"]] for s in SIDES], axis=1)


def clip_leg(clip, k):
    """The clip's leg length (its units): hip to knee plus knee to ankle at rest, the mean of
    both sides (``k``: rig joint -> clip joint index). Summed bone by bone, so a rest pose with a
    bent knee (an animation-only glTF rests in a frame of its dance) measures the whole leg: the
    straight hip-to-ankle line gave a Y Bot's dance 1.49 times its size, 18-36 cm above the floor."""
    X = clip.rest_positions
    return float(np.mean([np.linalg.norm(X[k[f"{s}_hip"]] - X[k[f"{s}_knee"]]) +
                          np.linalg.norm(X[k[f"{s}_knee"]] - X[k[f"{s}_ankle"]]) for s in SIDES]))


def _check_hips(clip, mapping):
    """Raise ``clip_bad_map`` when the joints mapped to the hips give no width across the body:
    at rest, or across the ground at the first frame (what faces the clip onto the character)."""
    left, right = (clip.names.index(mapping[f"{side}_hip"]) for side in SIDES)
    u = clip.up / np.linalg.norm(clip.up)
    size = max(float(np.ptp(clip.rest_positions, axis=0).max()), 1e-300)
    at_rest = clip.rest_positions[left] - clip.rest_positions[right]
    first = clip.positions[0, left] - clip.positions[0, right]
    for across, when in ((at_rest, "at rest"), (first - (first @ u) * u, "across the ground at the first frame")):
        if not np.all(np.isfinite(across)) or np.linalg.norm(across) < 1e-6 * size:
            raise ClipError(f"the clip's hips '{mapping['left_hip']}' and '{mapping['right_hip']}' lie at one "
                            f"place {when}, so they give no left and right: map the thigh joints with "
                            "map={clip joint: 'left_hip' / 'right_hip'}", code="clip_bad_map")


def _check_upright(clip, mapping):
    """Raise ``clip_not_humanoid`` when the clip's trunk (hips to the first of its neck, head,
    chest and spine joints) never stands within :data:`UPRIGHT_DEG` of its up: in the
    :data:`UPRIGHT_SHARE` of its frames where it stands straightest it still lies further over,
    as a bird's, a four-legged animal's or a crawl's does (a bird's fly loop played at knee
    correlation -0.19). A humanoid's death or roll starts upright and plays."""
    trunk = next((t for t in ("neck", "head", "chest", "spine") if t in mapping), None)
    if trunk is None:
        return
    k = {j: clip.names.index(mapping[j]) for j in ("left_hip", "right_hip", trunk)}
    u = clip.up / np.linalg.norm(clip.up)
    rise = clip.positions[:, k[trunk]] - 0.5 * (clip.positions[:, k["left_hip"]] + clip.positions[:, k["right_hip"]])
    cos = (rise @ u) / np.maximum(np.linalg.norm(rise, axis=1), 1e-300)
    tilt = float(np.percentile(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 100 * UPRIGHT_SHARE))
    if tilt > UPRIGHT_DEG:
        raise ClipError(f"the clip's trunk (hips to '{mapping[trunk]}') lies {tilt:.0f} degrees or more off its up "
                        f"{np.round(u, 3).tolist()} in all but {UPRIGHT_SHARE:.0%} of the frames played: a bird's, a "
                        "four-legged animal's or a crawl's motion, not a standing humanoid's, which a retarget "
                        "plays; play a range where it stands with start=/end=", code="clip_not_humanoid",
                        tilt=round(tilt, 1))


def _rest_up(Xr, k, up, names):
    """``(3,)`` the up of a clip's rest pose ``Xr (J,3)`` (rig joint -> index ``k``): the clip's
    ``up``, unless its rest hips' axis runs more along it than across the ground (a rest pose
    lying on its side: Bandai's BVH, spine along +x), then from the pelvis towards the first
    trunk joint the clip maps of neck, chest, spine and head, across the hips' axis. Raises
    ``clip_bad_map`` for a lying rest pose with no such joint off that axis (``names``: the
    clip's joint names, for the message)."""
    across = Xr[k["left_hip"]] - Xr[k["right_hip"]]
    if abs(across @ up) <= np.linalg.norm(across - (across @ up) * up):
        return up
    for trunk in TRUNK_JOINTS:
        if trunk in k:
            spine = Xr[k[trunk]] - 0.5 * (Xr[k["left_hip"]] + Xr[k["right_hip"]])
            spine = spine - (spine @ across) / (across @ across) * across
            if np.linalg.norm(spine) > 1e-6 * np.linalg.norm(across):
                return spine / np.linalg.norm(spine)
    raise ClipError(f"the clip's rest pose has its hips '{names[k['left_hip']]}' and '{names[k['right_hip']]}' "
                    "one above the other and no trunk joint off their axis, so it gives no up: map a neck, "
                    "chest or spine joint with map={clip joint: 'neck'}", code="clip_bad_map")


class _ZoneStrains:
    """Per frame, the largest edge strain about each handle that may be eased (``names``:
    driven, with a parent), and over all edges. An edge belongs to the handle whose proximal
    joint is nearest its middle at rest, or, where that handle is never eased
    (:data:`UNEASED`: the shin), to its child (the foot: easing the ankle relieved the
    Mannequin's running knees, 0.311 -> 0.296, easing the thigh did not, 0.311)."""

    def __init__(self, mesh, joints, driven):
        sites = [h for h in driven if HANDLES[h][2] is not None]
        self.names = [h for h in sites if h.split("_", 1)[-1] not in UNEASED]
        child = {HANDLES[h][2]: h for h in sites}
        owners = [h if h in self.names else child.get(h) for h in sites]
        owner = np.array([self.names.index(h) if h in self.names else -1 for h in owners])
        mid = 0.5 * (mesh.vertices[mesh.edges[:, 0]] + mesh.vertices[mesh.edges[:, 1]])
        near = owner[cKDTree(np.array([joints[HANDLES[h][0]] for h in sites])).query(mid)[1]]
        owned = np.flatnonzero(near >= 0)
        self.order = owned[np.argsort(near[owned], kind="stable")]
        counts = np.bincount(near[owned], minlength=len(self.names))
        self.columns = np.flatnonzero(counts > 0)          # names with edges
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[self.columns]
        self.edges = EdgeLengths(mesh)

    def __call__(self, frames):
        """``(N, h + 1)``: per frame of ``frames (N,n,3)`` each of ``names``' largest strain (0
        for one with no edge), then the largest of all."""
        out = np.zeros((len(frames), len(self.names) + 1))
        for f, P in enumerate(frames):
            strain = self.edges.strains(P)
            out[f, -1] = strain.max()
            if len(self.order):
                out[f, self.columns] = np.maximum.reduceat(strain[self.order], self.starts)
        return out


def _eases(strains, names):
    """``{handle: (N,) share}``: how much of its turn from its parent each handle of ``names``
    keeps, frame by frame, where its zone's strain (``strains (N, h + 1)`` of
    :class:`_ZoneStrains`) goes over the limit: :data:`EASE_TARGET` of the limit over the
    strain (at least :data:`EASE_LEAST`), its lowest within two frames either side, then
    averaged over five frames, so an eased joint neither pops in nor out."""
    out = {}
    for k, name in enumerate(names):
        worst = strains[:, k]
        if (worst > walkmetrics.STRAIN_LIMIT).any():
            share = np.clip(EASE_TARGET * walkmetrics.STRAIN_LIMIT / np.maximum(worst, 1e-12), EASE_LEAST, 1.0)
            share = minimum_filter1d(share, 5, mode="nearest")
            out[name] = np.convolve(np.pad(share, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    return out


def _rigid_legs(clip, mapping, rig):
    """``(clip, mapping, rigid)``: a clip whose legs are single bones from the hip (Kenney's
    ``leg-left``: a hip, no knee or ankle joint) with a knee and an ankle joint added to each,
    riding on the hip bone straight below it, at the heights above the floor (the clip's rest
    height 0, where game characters are modelled standing, or its lowest joint if lower) that
    the rig's own knee and ankle have over its hip; ``rigid`` whether they were added. Other
    clips are returned as they are, and so is one whose hips rest on its floor (a BVH's rest
    root at the origin with nothing below it: no leg length to read)."""
    legs = [f"{side}_{j}" for side in SIDES for j in ("knee", "ankle")]
    if any(j in mapping for j in legs) or not all(f"{side}_hip" in mapping for side in SIDES):
        return clip, mapping, False
    u = clip.up / np.linalg.norm(clip.up)
    floor = min(0.0, float((clip.rest_positions @ u).min()))
    Xr = clip.rest_positions
    names, parents, hips, rests = list(clip.names), list(clip.parents), [], []
    mapping = dict(mapping)
    for side in SIDES:
        hip = names.index(mapping[f"{side}_hip"])
        if Xr[hip] @ u - floor <= 1e-6 * max(np.ptp(clip.positions @ u), 1e-12):
            return clip, mapping, False            # no floor below the hips to hang the legs to
        rig_hip = rig.joints[f"{side}_hip"] @ rig.frame.up - rig.frame.floor
        parent = hip
        for joint in ("knee", "ankle"):
            share = (rig.joints[f"{side}_{joint}"] @ rig.frame.up - rig.frame.floor) / rig_hip
            rests.append(Xr[hip] - u * (1.0 - share) * (Xr[hip] @ u - floor))
            hips.append(hip)
            mapping[f"{side}_{joint}"] = f"{names[hip]}:{joint}"
            names.append(mapping[f"{side}_{joint}"])
            parents.append(parent)
            parent = len(names) - 1
    R, Rr = clip.rotations[:, hips], clip.rest_rotations[hips]
    turn = R @ np.swapaxes(Rr, 1, 2)[None]                        # each hip's rotation from rest
    positions = clip.positions[:, hips] + np.einsum("nkij,kj->nki", turn, np.array(rests) - Xr[hips])
    return replace(clip, names=names, parents=np.array(parents), positions=np.concatenate([clip.positions, positions], axis=1),
                   rotations=np.concatenate([clip.rotations, R], axis=1), rest_positions=np.vstack([Xr, rests]),
                   rest_rotations=np.concatenate([clip.rest_rotations, Rr])), mapping, True


class _Plan:
    """Every frame's handle maps ``maps (N,h,4,4)`` (handles in ``order``) and foot contacts
    ``contact (N,2)`` for one clip on one character (see the module docstring). An eased plan
    finds its own travel (:meth:`_stepped`): easing a leg over a few frames moves every later
    frame's pelvis, and those frames are solved again; keeping the first plan's travel instead
    took the Poser walk to 0.307 / 0.358 strain (SMPL / Mannequin, 0.295 / 0.294)."""

    def __init__(self, rig, clip, mapping, in_place, zones, undersides, body, eases=None):
        self.order, self.fps, self.zones, self.undersides, self.body = list(HANDLES), clip.fps, zones, undersides, body
        self.warnings = []
        joints, frame = rig.joints, rig.frame
        up = np.asarray(frame.up, dtype=np.float64)
        C = np.stack([frame.left, frame.up, frame.front], axis=1)        # body axes -> mesh
        X, Xr = clip.positions, clip.rest_positions
        k = {j: clip.names.index(c) for j, c in mapping.items()}
        u = clip.up / np.linalg.norm(clip.up)
        G_rest = C @ _body_axes(Xr[k["left_hip"]] - Xr[k["right_hip"]], _rest_up(Xr, k, u, clip.names)).T
        G_move = C @ _body_axes(X[0, k["left_hip"]] - X[0, k["right_hip"]], u).T
        leg = clip_leg(clip, k)
        self.scale = rig.leg_length / leg
        # rotations: each handle's D(t) (N,3,3)
        N = clip.frames
        D, A = {}, {}
        still = {f"{side}_{part}" for side in rig.still_arms for part in ARM_PARTS}
        for name, (a, b, parent, sources) in HANDLES.items():
            A[name] = self._alignment(name, a, b, parent, A, joints, k, Xr, G_rest, up)
            source = None if name in still else next((s for s in sources if s in k), None)
            if source is None:
                D[name] = D[parent] if parent else np.broadcast_to(np.eye(3), (N, 3, 3))
                continue
            j = k[source]
            relative = clip.rotations[:, j] @ clip.rest_rotations[j].T
            if name == "pelvis":
                relative = self._pelvis_turn(clip, k, relative)
            D[name] = G_move @ relative @ G_rest.T @ A[name]
        riders = [name for name, (_, _, _, sources) in HANDLES.items()
                  if name not in still and not any(s in k for s in sources)]
        self._limit_bends(D, eases or {})
        self._spread_arms(D, joints, frame, [side for side in SIDES if side not in rig.still_arms])
        if still:
            sides = sorted(rig.still_arms)
            self.warnings.append(f"the {' and '.join(sides)} arm{'s hang' if len(sides) > 1 else ' hangs'} fused to "
                                 "the body (rig.humanoid found no free arm there): carried with the chest")
        if riders:
            self.warnings.append(f"the clip has no joint for the handles {riders}: they turn with their parents")
        # the root: travel scaled by the legs, height above the clip's ground
        root, ankles = _root_and_ankles(X, k)         # root where the rig's pelvis joint is
        ground = float(np.percentile((ankles @ u).min(axis=1), 5))
        travel = (root - root[0]) @ G_move.T * self.scale
        travel -= np.outer(travel @ up, up)
        rest_ankle = np.mean([joints[f"{s}_ankle"] @ up for s in SIDES])
        height = rest_ankle + self.scale * (root @ u - ground)
        self.contact = footing.contacts(ankles, u, leg, clip.fps)
        if not self.contact.any():
            self.warnings.append("no foot is planted anywhere in the clip (none is both near its ground and "
                                 "slow): the feet follow the clip, nothing is held, and max_foot_slide measures none")
        self.straightness = {s: _straightness(joints, s) for s in SIDES}
        self.joints, self.left = joints, np.asarray(frame.left, dtype=np.float64)
        standing = joints["pelvis"] + np.outer(height - joints["pelvis"] @ up, up)
        passing = footing.passed_over(self.contact, root, u, leg)
        travel = self._stepped(travel, self._forward(standing, D), up, passing)
        pelvis = standing + travel
        # forward kinematics on the character's joints, then the held feet and their legs
        positions = self._forward(pelvis, D)
        lift = np.outer(self._lift(positions, D, up), up)
        pelvis = pelvis + lift
        positions = {name: p + lift for name, p in positions.items()}
        feet = self._held_feet(D, positions)
        pelvis = pelvis - np.outer(self._drop(positions, feet, up), up)
        self._clear(D, feet, self._forward(pelvis, D), up, frame.height)
        for f, (side, (R_foot, ankle, held)) in enumerate(zip(SIDES, feet)):
            self._reach(side, D, pelvis, R_foot, ankle, held, self.contact[:, f])
        positions = self._forward(pelvis, D)
        for f, (side, (_, ankle, _)) in enumerate(zip(SIDES, feet)):    # planted feet exactly where held
            positions[f"{side}_foot"] = np.where(self.contact[:, f, None], ankle, positions[f"{side}_foot"])
        if in_place:
            positions = {name: p - travel for name, p in positions.items()}
        self.maps = np.tile(np.eye(4), (N, len(self.order), 1, 1))
        for i, name in enumerate(self.order):
            centre = joints[HANDLES[name][0]]
            self.maps[:, i, :3, :3] = D[name]
            self.maps[:, i, :3, 3] = positions[name] - D[name] @ centre
        self._above_floor(up, frame.floor, frame.height)

    def _above_floor(self, up, floor, height):
        """Raise every frame's handles (in place in ``maps``) so that none but the feet reaches under
        the character's ``floor`` (mesh units along ``up``), the rise spread over
        :data:`RAISE_SECONDS` either side so that it comes and goes smoothly: a clip that rolls,
        falls or lies on the ground (the Knight's roll on the Knight: its shoulder 25 % of its
        ``height`` under the floor) lays a body thicker than its own. Feet keep their own floor
        (:meth:`_lift`, :meth:`_clear`), so a walk is not raised."""
        lowest = np.min([_lowest(self.maps[:, i, :3, :3], self.maps[:, i, :3, 3], self.body[name], up)
                         for i, name in enumerate(self.order) if name in self.body], axis=0)
        need = np.maximum(floor - lowest, 0.0)
        if not need.any():
            return
        width = _spread_width(self.fps)
        need = uniform_filter1d(maximum_filter1d(need, width, mode="nearest"), width, mode="nearest")
        self.maps[:, :, :3, 3] += need[:, None, None] * up
        if need.max() > 0.01 * height:
            self.warnings.append(f"the body rises up to {need.max() / height:.1%} of its height where the clip lays it "
                                 "under the floor (a roll, a fall, a body lying down thicker than the clip's)")

    def _pelvis_turn(self, clip, k, relative):
        """``(N,3,3)`` the pelvis' turn from rest: the clip's root rotation ``relative``, or, where
        that turns its hips and spine elsewhere than they go (by a median over
        :data:`PELVIS_SPIN_DEG`: a video-estimated clip's root spun 90 degrees above hip joints
        at its own place, which undo it), the turn of the frame its hips and spine span."""
        trunk = next((t for t in TRUNK_JOINTS if t in k), None)
        if trunk is None:
            return relative

        def frames(X):
            """``(...,3,3)`` columns left, up, front of the hips and spine, None where they span none."""
            across = X[..., k["left_hip"], :] - X[..., k["right_hip"], :]
            rise = X[..., k[trunk], :] - 0.5 * (X[..., k["left_hip"], :] + X[..., k["right_hip"], :])
            left = across / np.maximum(np.linalg.norm(across, axis=-1, keepdims=True), 1e-300)
            rise = rise - np.sum(rise * left, axis=-1, keepdims=True) * left
            size = np.linalg.norm(across, axis=-1).min(), np.linalg.norm(rise, axis=-1).min()
            if min(size) <= 1e-6 * float(np.ptp(clip.rest_positions, axis=0).max()):
                return None
            up = rise / np.linalg.norm(rise, axis=-1, keepdims=True)
            return np.stack([left, up, np.cross(left, up)], axis=-1)

        now, rest = frames(clip.positions), frames(clip.rest_positions)
        if now is None or rest is None:     # hips at one place, or a trunk joint between them
            return relative
        spanned = now @ rest.T
        apart = Rotation.from_matrix(np.swapaxes(relative, 1, 2) @ spanned).magnitude()
        if np.degrees(np.median(apart)) <= PELVIS_SPIN_DEG:
            return relative
        self.warnings.append(f"the clip's root rotation turns its hips {np.degrees(np.median(apart)):.0f} degrees "
                             "from where its hip joints go: the pelvis turns as its hips and spine do")
        return spanned

    @staticmethod
    def _alignment(name, a, b, parent, A, joints, k, Xr, G_rest, up):
        """The rest alignment ``A`` of one handle's bone: trunk handles none, a limb the least
        rotation from the character's rest bone onto the clip's (its parent's where the clip
        lacks either end). A foot turns about ``up`` only: both stand flat at rest, and the
        clip's toe joint (a skeleton's ball of the foot) lies lower and nearer than the rig's
        toe tip, so the whole bone would tip the foot toes down (Ely's own take: feet moved
        8 % of her height, where her skinning moves them 0.1 %). A foot bone that runs more
        down than forward (its level part under :data:`FLAT_FOOT` of it) gives no facing: none."""
        if name in _TRUNK:
            return np.eye(3)
        if a in k and b in k and b in joints:
            ours, theirs = joints[b] - joints[a], G_rest @ (Xr[k[b]] - Xr[k[a]])
            if name.endswith("_foot"):
                level = [v - (v @ up) * up for v in (ours, theirs)]
                flatness = [np.linalg.norm(w) / max(np.linalg.norm(v), 1e-300) for v, w in zip((ours, theirs), level)]
                if min(flatness) < FLAT_FOOT:
                    return np.eye(3)     # a toe joint below its ankle (Axis Neuron's ForeFoot) says no facing
                ours, theirs = level
            return rotation_between(ours[None], theirs[None])[0]
        return A[parent] if parent not in _TRUNK else np.eye(3)

    @staticmethod
    def _spread_arms(D, joints, frame, sides):
        """Keep each upper arm of ``sides`` (in place in ``D``, the forearm and hand with it) at
        least :data:`ARM_HANG_DEG` from hanging down, turning it out about the chest's front."""
        down = -np.asarray(frame.up, dtype=np.float64)
        floor = np.cos(np.radians(ARM_HANG_DEG))
        for side in sides:
            sign = SIDES[side]
            arm = [f"{side}_{p}" for p in ARM_PARTS]
            d = D[arm[0]] @ (joints[f"{side}_elbow"] - joints[f"{side}_shoulder"])
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            chest_down = D["chest"] @ down
            out = D["chest"] @ (sign * np.asarray(frame.left, dtype=np.float64))
            below = np.einsum("ni,ni->n", d, chest_down)
            aside = np.einsum("ni,ni->n", d, out)
            r = np.hypot(below, aside)
            turn = np.arccos(np.clip(floor / np.maximum(r, 1e-12), -1.0, 1.0)) - np.arctan2(aside, below)
            turn = np.where(r > floor, np.maximum(turn, 0.0), 0.0)          # r <= floor: far enough forward
            if not turn.any():
                continue
            spread = Rotation.from_rotvec(np.cross(chest_down, out) * turn[:, None]).as_matrix()  # down to out
            for name in arm:
                D[name] = spread @ D[name]

    def _limit_bends(self, D, eases):
        """Bend and twist every zoned handle (in place in ``D``) at most what its free zone can
        carry, its descendants turning with it: the swing of its bone relative to its parent
        softly to :meth:`_Zone.bend_limit`, its twist about the bone to :meth:`_Zone.twist_limit`
        (:func:`_soft_limit`: unchanged below half the limit, slowly rising beyond); a handle of
        ``eases`` (handle -> ``(N,)`` share, :func:`_eases`) keeps that share of its turn."""
        limited = {}
        for name, (_, _, parent, _) in HANDLES.items():
            if parent is None:
                limited[name] = D[name]
                continue
            relative = np.swapaxes(D[parent], 1, 2) @ D[name]
            zone = self.zones.get(name)
            if zone is not None:
                relative = _limited(relative, zone.u_c, zone.bend_limit, zone.twist_limit)
            if name in eases:   # keep that share of the turn (rotation vector scaled)
                turn = Rotation.from_matrix(relative).as_rotvec() * eases[name][:, None]
                relative = Rotation.from_rotvec(turn).as_matrix()
            limited[name] = limited[parent] @ relative
        D.update(limited)

    def _stepped(self, travel, positions, up, passing):
        """``(N,3)`` the pelvis' travel over the ground: from a frame to the next while a foot
        stays in a contact that the body passes over (``passing (N,2)``), as far as the
        character's own leg carries the body over it (the foot's forward-kinematics step
        relative to the pelvis, ``positions`` of a pelvis that stays put; averaged over such
        feet); elsewhere the clip's scaled ``travel (N,3)``, at the speed the legs kept within
        :data:`STEP_WINDOW` seconds. Limited bends and eased joints shorten the stride: at the
        clip's own travel the body left its held foot behind (CMU 131_01 on SMPL: by 0.43 legs
        over one stance; the pelvis came down 0.55 m to reach it, 0.46 strain). Feet the body
        does not pass over (a dance's sway above shuffling feet) leave the clip's travel as it is."""
        steps = np.diff(travel, axis=0)                                    # (N-1,3)
        planted = passing[1:] & passing[:-1]                               # (N-1,2)
        count = planted.sum(axis=1)
        used = count > 0
        if not used.any():
            return travel
        feet = np.stack([positions[f"{side}_foot"] for side in SIDES], axis=1)   # (N,2,3)
        carried = -np.diff(feet - np.einsum("nf,i->nfi", feet @ up, up), axis=0)  # (N-1,2,3)
        carried = np.einsum("nf,nfi->ni", planted, carried) / np.maximum(count, 1)[:, None]
        width = 2 * int(round(STEP_WINDOW * self.fps)) + 1
        clip_way, legs_way = (uniform_filter1d(x * used, width, mode="constant")
                              for x in (np.einsum("ni,ni->n", steps, steps), np.einsum("ni,ni->n", carried, steps)))
        speed = np.clip(np.divide(legs_way, clip_way, out=np.ones_like(clip_way), where=clip_way > 0), 0.0, 1.0)
        steps = np.where(used[:, None], carried, steps * speed[:, None])
        return np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])

    def _forward(self, pelvis, D):
        """``{handle: (N,3)}`` proximal joint positions: each hangs from its parent's handle."""
        positions = {"pelvis": pelvis}
        for name, (_, _, parent, _) in HANDLES.items():
            if parent is not None:
                positions[name] = positions[parent] + self._bone(name, D)
        return positions

    def _bone(self, name, D):
        """``(N,3)`` from the parent handle's proximal joint to this handle's, posed: the rest
        bone between them plus the free zone's arc (:meth:`_arc`), turned by the parent."""
        pa = HANDLES[HANDLES[name][2]][0]
        bone = self.joints[HANDLES[name][0]] - self.joints[pa] + self._arc(name, D)
        return np.einsum("nij,nj->ni", D[HANDLES[name][2]], bone)

    def _arc(self, name, D):
        """``(N,3)`` where the handle's proximal joint moves, in its parent's rest frame, so that
        the free zone between the two handles bends as an arc of its rest length instead of
        folding about the joint (:func:`_arc_offset`); zero where either handle is not driven."""
        zone = self.zones.get(name)
        if zone is None:
            return np.zeros((len(D[name]), 3))
        relative = np.swapaxes(D[HANDLES[name][2]], 1, 2) @ D[name]
        return _arc_offset(relative, zone.l1, zone.l2, zone.u_p, zone.u_c)

    def _lift(self, positions, D, up):
        """``(N,)`` how far the whole body rises in each frame (down where negative, mesh units)
        so that each foot stands on the floor as it will be held: through each contact, the
        sink of the foot's underside under its rest height at the contact's first frame (the
        larger of two feet's where contacts overlap), interpolated between contacts and spread over
        :data:`RAISE_SECONDS` either side, and at least the median over the contact frames of the
        lower foot's sink. The character's feet, longer below the ankle than the clip's, sank
        under the floor (the Poser walk on SMPL: 4.9 % of the height in a median stance frame),
        and its legs, bent less than the clip's where a zone limits them, pushed the held feet
        of CMU 131_01's crouch 18 % under it (now 3 %; strain 0.37 -> 0.35). A rise that changes
        frame by frame within a contact bent the held knee off the clip's (131_03: knee
        correlation 0.85 -> 0.67); the median alone left the crouch under the floor."""
        sinks = {side: rest - _lowest(D[f"{side}_foot"], positions[f"{side}_foot"], points, up)
                 for side, (points, rest) in self.undersides.items()}   # each foot's lowest under its rest height
        sink = np.maximum(*sinks.values())
        held = self.contact.any(axis=1)
        if not held.any():
            return np.full(len(sink), max(float(np.median(sink)), 0.0))
        rise = np.full(len(sink), np.nan)
        for f, side in enumerate(SIDES):
            for a, b in footing.runs(self.contact[:, f]):        # the foot as it will be held
                rise[a:b] = np.fmax(rise[a:b], sinks[side][a])
        known = np.flatnonzero(~np.isnan(rise))
        rise = np.interp(np.arange(len(rise)), known, rise[known])
        return np.maximum(uniform_filter1d(rise, _spread_width(self.fps), mode="nearest"), np.median(sink[held]))

    def _held_feet(self, D, positions):
        """Per foot ``(rotation (N,3,3), ankle (N,3), held (N,) bool)``: the foot's target, the
        clip's except where held (in contact, then easing back over :data:`RELEASE`)."""
        out = []
        for f, side in enumerate(SIDES):
            R, ankle = D[f"{side}_foot"].copy(), positions[f"{side}_foot"].copy()
            held = np.zeros(len(R), dtype=bool)
            for a, b in footing.runs(self.contact[:, f]):
                R[a:b], ankle[a:b] = R[a], ankle[a]
                held[a:b] = True
                ease, w = _release(b, len(R), self.fps)
                if len(ease):
                    fk = D[f"{side}_foot"][ease]
                    back = Rotation.from_matrix(np.swapaxes(fk, 1, 2) @ R[a]).as_rotvec() * w[:, None]
                    R[ease] = fk @ Rotation.from_rotvec(back).as_matrix()
                    ankle[ease] = positions[f"{side}_foot"][ease] + w[:, None] * (ankle[a] - positions[f"{side}_foot"][b - 1])
                    held[ease] = True
            out.append((R, ankle, held))
        return out

    def _clear(self, D, feet, positions, up, height):
        """Turn each foot off the ground (in place in ``D``, and in its held target ``feet`` as
        :meth:`_held_feet` gives them while it eases back) that its forward kinematics
        ``positions`` sink into the floor about its own left axis, by the least whole degree, at
        most :data:`FOOT_TURN_MOST`, that clears it (or sinks it least): toes that drag through
        the floor on a swing rise, a heel that strikes under it levels; the leg is left as the
        clip bends it (bending the knee to lift the foot strained the hips: CMU 131_01, SMPL,
        0.37 -> 0.70). Within ``1e-6 * height`` of the floor counts as on it (rounding)."""
        steps = np.arange(1, FOOT_TURN_MOST + 1)
        angles = np.radians(np.concatenate([[0], np.stack([steps, -steps], axis=1).ravel()]))  # by size
        touch = 1e-6 * height                          # rounding, not sinking
        for f, (side, (R, ankle, held)) in enumerate(zip(SIDES, feet)):
            name = f"{side}_foot"
            R = np.where(held[:, None, None], R, D[name])
            ankle = np.where(held[:, None], ankle, positions[name])
            points, rest = self.undersides[side]
            axes = np.einsum("nij,j->ni", R, self.left)
            turns = Rotation.from_rotvec((axes[:, None, :] * angles[None, :, None]).reshape(-1, 3)).as_matrix()
            turned = turns.reshape(len(R), len(angles), 3, 3) @ R[:, None]           # (N,a,3,3)
            under = rest - _lowest(turned, ankle[:, None], points, up)             # (N,a)
            clear = under <= touch
            best = np.where(clear.any(axis=1), clear.argmax(axis=1), under.argmin(axis=1))
            free = ~self.contact[:, f] & (best > 0)
            R = turned[np.arange(len(R)), best]
            D[name] = np.where((free & ~held)[:, None, None], R, D[name])
            feet[f][0][free & held] = R[free & held]

    def _drop(self, positions, feet, up):
        """``(N,)`` how far the pelvis must come down for every planted leg to reach its ankle
        as bent as the clip's knee makes it (its forward kinematics' hip-to-ankle distance, at
        most the straightness of :data:`REACH`): a stance on bent knees stays on bent knees
        instead of straightening under a higher pelvis (CMU 131_01, SMPL: knee correlation with
        the clip's 0.77 -> 0.79, the Poser walk's 0.86 -> 0.94). A released foot easing back is
        not planted: it may stop short of its target instead of
        pulling the body down, and with it the other leg's knee and hip (SMPL, Poser walk: the
        landing leg's hip flexed 10 degrees more, 0.39 strain at the buttock); the drop a
        contact ended with eases out over its release instead (the Mannequin's Poser walk: the
        pelvis rose 0.09 legs in one frame, and the solve warm-started across it strained 0.43
        where it converges at 0.34)."""
        drop = np.zeros(len(feet[0][1]))
        for side, (_, ankle, _), held in zip(SIDES, feet, self.contact.T):
            bent = np.linalg.norm(positions[f"{side}_foot"] - positions[f"{side}_thigh"], axis=1)
            reach = np.minimum(self.straightness[side] * _leg_lengths(self.joints, side).sum(), bent)
            v = ankle - positions[f"{side}_thigh"]
            along = v @ up
            need = along * along - (np.einsum("ni,ni->n", v, v) - reach * reach)
            lower = np.where(need >= 0, -along - np.sqrt(np.maximum(need, 0.0)), -along)
            planted = np.where(held, np.maximum(lower, 0.0), 0.0)
            for _, b in footing.runs(held):      # the body rises back over the release, not at once
                ease, w = _release(b, len(drop), self.fps)
                planted[ease] = np.maximum(planted[ease], planted[b - 1] * w)
            drop = np.maximum(drop, planted)
        return drop

    def _reach(self, side, D, pelvis, R_foot, ankle, held, planted):
        """Bend one leg (in place in ``D``) where ``held (N,)`` so that its shin ends at the held
        ``ankle (N,3)``, in the plane of the clip's knee, and give the foot its held rotation; a
        leg short of it where ``planted (N,)`` is reported. The thigh and shin
        are the posed bones of :meth:`_bone`, whose arcs change with the bend: :data:`IK_PASSES`
        passes of two-bone inverse kinematics settle them."""
        if not held.any():
            return
        thigh, shin, foot = (f"{side}_{p}" for p in ("thigh", "shin", "foot"))
        h = held[:, None, None]
        D[foot] = np.where(h, R_foot, D[foot])
        for _ in range(IK_PASSES):
            hip = pelvis + self._bone(thigh, D)
            upper, lower = self._bone(shin, D), self._bone(foot, D)
            knee, tip = self._two_bones(hip, upper, lower, ankle, D[thigh] @ self._leg_front(side),
                                        self.straightness[side])
            turn_thigh = rotation_between(upper, knee - hip)
            turn_shin = rotation_between(np.einsum("nij,nj->ni", turn_thigh, lower), tip - knee)
            D[thigh] = np.where(h, turn_thigh @ D[thigh], D[thigh])
            D[shin] = np.where(h, turn_shin @ turn_thigh @ D[shin], D[shin])
        end = pelvis + self._bone(thigh, D) + self._bone(shin, D) + self._bone(foot, D)
        gap = float(np.linalg.norm(ankle - end, axis=1)[planted].max(initial=0.0))
        if gap > UNREACHED * _leg_lengths(self.joints, side).sum():
            self.warnings.append(f"the {side} leg falls {gap:.3g} mesh units short of its held foot: the "
                                 "free zone above the ankle stretches")

    def _leg_front(self, side):
        """``(3,)`` the foot's rest direction (ankle to toe): where a straight leg bends its knee."""
        return self.joints[f"{side}_toe"] - self.joints[f"{side}_ankle"]

    @staticmethod
    def _two_bones(hip, upper, lower, target, front, reach):
        """``(knee, tip)`` each ``(N,3)``: a chain from ``hip (N,3)`` of the lengths of ``upper``
        and ``lower (N,3)`` reaching ``target (N,3)`` (straightened to at most ``reach`` of
        its length), its knee in the plane of the current one (``hip + upper``), or towards
        ``front (N,3)`` where that is straight or bent backwards (knees only flex: an arc's
        shift of the hip by a few millimetres would otherwise tip a straight leg backwards)."""
        L1, L2 = np.linalg.norm(upper, axis=1), np.linalg.norm(lower, axis=1)
        v = target - hip
        d = np.clip(np.linalg.norm(v, axis=1), np.abs(L1 - L2) + 1e-9 * (L1 + L2), reach * (L1 + L2))
        axis = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)

        def across(x):
            return x - np.einsum("ni,ni->n", x, axis)[:, None] * axis

        bend, front = across(upper), across(front)
        small = (np.linalg.norm(bend, axis=1) < 1e-3 * L1) | (np.einsum("ni,ni->n", bend, front) < 0)
        bend[small] = front[small]
        bend /= np.maximum(np.linalg.norm(bend, axis=1, keepdims=True), 1e-12)
        cos = np.clip((L1 * L1 + d * d - L2 * L2) / (2 * L1 * d), -1.0, 1.0)
        knee = hip + L1[:, None] * (cos[:, None] * axis + np.sqrt(1 - cos * cos)[:, None] * bend)
        return knee, hip + d[:, None] * axis


@dataclass(frozen=True)
class _Zone:
    """The free zone between a handle and its parent, as two straight pieces meeting at the
    handle's proximal joint: ``l1`` mesh units along the unit ``u_p (3,)`` from the parent's
    rigid core to the joint, ``l2`` along ``u_c (3,)`` from the joint to the handle's core, whose
    vertices lie at most ``radius`` mesh units from its bone."""

    l1: float
    l2: float
    u_p: np.ndarray
    u_c: np.ndarray
    radius: float
    share: float = BEND_SHARE

    @property
    def bend_limit(self):
        """Radians an arc of this zone may bend with its outer side stretched by
        ``share`` of the strain limit (:data:`BEND_SHARE`, :data:`BEND_SHARES`)."""
        return self.share * walkmetrics.STRAIN_LIMIT * (self.l1 + self.l2) / self.radius

    @property
    def twist_limit(self):
        """Radians the zone may twist: shear of ``angle radius / length`` stretches its diagonal
        edges by half that, so :data:`TWIST_REACH` times the bend limit."""
        return TWIST_REACH * self.bend_limit


def _zones(handles, mesh, joints, glue=None):
    """``{handle: _Zone}``: the free zone between each driven handle and its parent (see
    :class:`_Zone`) on ``mesh``. ``u_p`` is the parent's bone where it ends at the joint
    (else, as for a thigh on the pelvis, the handle's own), ``u_c`` the handle's own bone. A
    zone is a bent tube only where the two run on: a child turning off by more than
    :data:`ZONE_TURN_DEG` at rest (a foot off the shin) has none, and turns about its joint;
    nor has a child whose rigid core no free surface joins to its parent's
    (:func:`_joined_cores`, through the mesh's edges and the deformer's ``glue (g,2)``): a
    robot's forearm piece beside its upper arm's has nothing between them to stretch, and a
    tube's limit held RobotExpressive's 84-degree elbow to 19."""
    V = mesh.vertices
    joined = _joined_cores(handles, mesh, np.zeros((0, 2), dtype=np.int64) if glue is None else glue)
    zones = {}
    for name, (a, b, parent, _) in HANDLES.items():
        if parent is None or name not in handles or parent not in handles or b not in joints:
            continue
        if (name, parent) not in joined:
            continue
        pa, pb = HANDLES[parent][:2]
        u_c = _unit(joints[b] - joints[a])
        u_p = _unit(joints[a] - joints[pa]) if pb == a else u_c
        if u_c @ u_p < np.cos(np.radians(ZONE_TURN_DEG)):
            continue
        core = _core(handles[name], V) - joints[a]
        l1 = -np.max((_core(handles[parent], V) - joints[a]) @ u_p)
        l2 = np.min(core @ u_c)
        if l1 > 0 and l2 > 0:
            radius = np.linalg.norm(core - np.outer(core @ u_c, u_c), axis=1).max()
            share = BEND_SHARES.get(name.split("_", 1)[-1], BEND_SHARE)   # left_upper_arm -> upper_arm
            zones[name] = _Zone(float(l1), float(l2), u_p, u_c, float(radius), share)
    return zones


def _joined_cores(handles, mesh, glue):
    """``{(a, b)}`` (both orders) of the handles (name -> handle) whose rigid cores
    (:func:`_core_ids`) a surface joins: a mesh edge from one to the other, or a connected piece
    of free vertices (in no core; joined by edges and ``glue (g,2)``) that both touch, by an
    edge or glue (a knee cover glued to a thigh piece and a shin piece bends as a tube). Glue
    from one handle to another joins nothing, from core to core or rim to rim: two pieces
    turn about their joint (a robot's knee plates, whose rims bend to stay together,
    :data:`engine.core.rigging.humanoid.PLATE_BAND`; as a zone, their tube's limit held a
    Quaternius mech's 73-degree running knee to 48). Touched by mesh edges only, a Quaternius
    runner's knee cover lost its zone and stretched 0.81."""
    core, held = np.full(mesh.n_vertices, -1), np.full(mesh.n_vertices, -1)
    names = list(handles)
    for k, name in enumerate(names):
        core[_core_ids(handles[name])] = k
        held[handles[name].vertices] = k
    glue = glue[(held[glue] < 0).any(axis=1) | (held[glue[:, 0]] == held[glue[:, 1]])]
    E = np.vstack([mesh.edges, glue])
    free = core < 0
    inner = E[free[E].all(axis=1)]
    piece = connected_components(sp.csr_matrix((np.ones(len(inner)), (inner[:, 0], inner[:, 1])),
                                                shape=(mesh.n_vertices,) * 2), directed=False)[1]
    rim = E[free[E[:, 0]] != free[E[:, 1]]]
    rim = np.where(free[rim[:, :1]], rim[:, ::-1], rim)          # (core vertex, free vertex)
    touching = np.unique(np.stack([core[rim[:, 0]], piece[rim[:, 1]]], axis=1), axis=0)
    joined = set()
    for p in np.unique(touching[:, 1]):
        around = touching[touching[:, 1] == p, 0]
        joined |= {(names[a], names[b]) for a in around for b in around if a != b}
    direct = mesh.edges[(core[mesh.edges] >= 0).all(axis=1)]
    joined |= {(names[a], names[b]) for a, b in core[direct] if a != b}
    return joined | {(b, a) for a, b in joined}


def _core(handle, V):
    """``(k,3)`` rest positions of a handle's rigid vertices (:func:`_core_ids`)."""
    return V[_core_ids(handle)]


def _core_ids(handle):
    """``(k,)`` ids of a handle's rigid vertices (weight 1; all of them if none is)."""
    rigid = handle.weights >= 1.0
    return handle.vertices[rigid] if rigid.any() else handle.vertices


def _arc_offset(R, l1, l2, u_p, u_c):
    """``(N,3)`` shift of a child handle's joint, in the parent's rest frame, for the child turned
    by ``R (N,3,3)`` relative to its parent: the free zone (``l1`` along ``u_p`` to the joint,
    ``l2`` along ``u_c`` after it) bends as a circular arc of length ``l1 + l2`` from the parent's
    tangent ``u_p`` to the child's ``R u_c``, instead of the two pieces turning about the joint
    (whose ends come ``l (1 - cos(phi/2))``-ish closer, crushing the inner side). Zero at rest:
    the rest zone's own difference from an arc rides with the child."""
    def shift(w):
        s = u_p + w
        chord = np.linalg.norm(s, axis=-1, keepdims=True)
        phi = 2.0 * np.arccos(np.clip(0.5 * chord, 0.0, 1.0))                 # angle from u_p to w
        along = np.sinc(phi / (2 * np.pi)) * s / np.maximum(chord, 1e-12)      # unit arc's chord
        return (l1 + l2) * along - l1 * u_p - l2 * w
    return shift(R @ u_c) - R @ shift(u_c)


def _limited(R, axis, bend, twist):
    """``(N,3,3)`` rotations ``R (N,3,3)`` with their swing of the unit ``axis (3,)`` softly
    limited to ``bend`` radians and their twist about it to ``twist`` (:func:`_soft_limit`),
    each about its own axis: ``R = swing twist``."""
    moved = R @ axis
    swing = rotation_between(np.broadcast_to(axis, moved.shape), moved)
    turn = Rotation.from_matrix(np.swapaxes(swing, 1, 2) @ R).as_rotvec() @ axis    # about the axis
    angle = np.arccos(np.clip(moved @ axis, -1.0, 1.0))
    swing_vec = Rotation.from_matrix(swing).as_rotvec()
    swing_vec *= (_soft_limit(angle, bend) / np.maximum(angle, 1e-12))[:, None]
    twist_vec = np.outer(np.sign(turn) * _soft_limit(np.abs(turn), twist), axis)
    return Rotation.from_rotvec(swing_vec).as_matrix() @ Rotation.from_rotvec(twist_vec).as_matrix()


def _soft_limit(x, limit):
    """``(N,)`` non-negative ``x`` unchanged up to half of ``limit``, then growing as a logarithm
    (slope 1 there, ``limit / 2 x`` beyond): at ``limit`` it gives 0.85 of it, at twice the limit
    1.2. Never flat, so a limited joint still rises and falls with the clip's (a flat cap lost
    the CMU crouch's knees, 40 to 130 degrees: correlation 0.97 -> 0.79)."""
    knee = 0.5 * limit
    return np.where(x <= knee, x, knee + knee * np.log1p(np.maximum(x - knee, 0.0) / max(knee, 1e-12)))


def _unit(v):
    return v / np.linalg.norm(v)


def _straightness(joints, side):
    """The most a held leg on one side is straightened, as a fraction of its length:
    :data:`REACH`, or the rest leg's own straightness (hip-ankle distance over thigh plus
    shin) up to :data:`STRAIGHTEST` where that is more."""
    hip, ankle = joints[f"{side}_hip"], joints[f"{side}_ankle"]
    rest = np.linalg.norm(ankle - hip) / _leg_lengths(joints, side).sum()
    return float(np.clip(rest, REACH, STRAIGHTEST))


def _leg_lengths(joints, side):
    """``(2,)`` the character's thigh and shin lengths on one side, mesh units."""
    hip, knee, ankle = (joints[f"{side}_{j}"] for j in ("hip", "knee", "ankle"))
    return np.array([np.linalg.norm(knee - hip), np.linalg.norm(ankle - knee)])


def _body_axes(across, up):
    """``(3,3)`` columns ``[left, up, front]`` of a body whose hips run ``across (3,)`` (right to
    left) under the unit ``up``: front is ``left x up``."""
    left = across - (across @ up) * up
    left /= np.linalg.norm(left)
    return np.stack([left, up, np.cross(left, up)], axis=1)


def _release(end, frames, fps):
    """``(ease (e,), w (e,))``: the frames from a contact's ``end`` (exclusive stop) over
    :data:`RELEASE` seconds at ``fps``, within ``frames``, and how much of the held state each
    keeps (from about 1 down to about 0)."""
    ease = np.arange(end, min(end + int(round(RELEASE * fps)), frames))
    return ease, 1.0 - (ease - end + 1) / (len(ease) + 1)


def _spikes(strains):
    """``(N,)`` bool: frames of ``strains (N,)`` over the strain limit and :data:`SPIKE` over
    the lower of their two neighbours (the first and last frame: their one neighbour)."""
    padded = np.r_[strains[:1], strains, strains[-1:]]
    return (strains > walkmetrics.STRAIN_LIMIT) & (strains > np.minimum(padded[:-2], padded[2:]) + SPIKE)


def _assessed(result, mesh, rig, clip, mapping, strains, edges):
    """``result`` with strain (``strains (N,)``: each frame's largest, as the easing measured
    them over the mesh's ``edges``, its :class:`EdgeLengths`), folded faces and knee angles
    (surface and clip) measured."""
    frame = int(np.argmax(strains))
    result.max_strain = float(strains[frame])
    result.strained = result.max_strain > walkmetrics.STRAIN_LIMIT
    result.max_folded_faces = int(walkmetrics.folded_faces(mesh, result.vertices).max())
    joints = rig.joints
    result.knee_angles = np.stack([walkmetrics.leg_knee_angles(mesh.vertices, result.vertices, joints, s, rig.handles)
                                   for s in SIDES], axis=1)
    result.clip_knee_angles = np.stack([_clip_knee(clip, mapping, s) for s in SIDES], axis=1)
    result.knee_flexion = float(result.knee_angles.max())
    correlations = [np.corrcoef(result.knee_angles[:, f], result.clip_knee_angles[:, f])[0, 1]
                    for f in range(2) if np.ptp(result.clip_knee_angles[:, f]) > 1.0 and np.ptp(result.knee_angles[:, f]) > 0]
    result.knee_correlation = float(min(correlations)) if correlations else None
    if result.strained:
        e = int(np.argmax(edges.strains(result.vertices[frame])))
        middle = 0.5 * (mesh.vertices[edges.a[e]] + mesh.vertices[edges.b[e]])
        near = min(joints, key=lambda j: np.linalg.norm(joints[j] - middle)).replace("_", " ")
        result.warnings.append(f"strained: edges stretch by up to {result.max_strain:.1%} "
                               f"(limit {walkmetrics.STRAIN_LIMIT:.0%}), most at {result.times[frame]:.2f} s by the "
                               f"{near}: the clip turns the joints there further than the surface about them "
                               "stretches within the limit (play less of it with start=/end=, or accept the look)")
    return result


def _clip_knee(clip, mapping, side):
    """``(N,)`` the clip's own knee flexion on one side, degrees relative to its rest pose."""
    ids = [clip.names.index(mapping[f"{side}_{j}"]) for j in ("hip", "knee", "ankle")]

    def flexion(P):
        return walkmetrics.flexion(*(P[..., i, :] for i in ids))

    return flexion(clip.positions) - flexion(clip.rest_positions)
