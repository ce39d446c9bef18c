"""The evaluation matrix's scenarios: what is rendered, and what each is compared with.

Two groups. ``base``: the renderer's original scenes (flat pale shapes behind a still hand,
two cameras exposed at the same instant), varied in rig, palette, clutter, light and speed;
their names and specs are kept so figures stay comparable over time. ``realism``: what
real takes add and the base group never shows (each option of ``SessionSpec`` in turn,
then all together): real photographs behind the hand, objects of the markers' colours
beside it (at its depth and behind it, the marker visible and hidden), free-running
cameras (the right view late, early or drifting, with and without ``timestamps.csv``),
exposure blur, a moving palm with 0, 1 and 3 palm markers, pinches.

A scenario's ``reference`` names the scenario that renders the same take with the option
off (in sync, sharp): the table shows its RMSE as a ratio of the reference's (an issue's
"within 15 % of the same take rendered in sync").
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

from handrecon.synth.exposure import ExposureSpec
from handrecon.synth.lookalikes import LookalikeSpec
from handrecon.synth.motion import PalmMotion
from handrecon.synth.scene import BackgroundSpec
from handrecon.synth.session import SessionSpec, renderer_version
from handrecon.synth.timing import CameraTiming


@dataclass
class Scenario:
    """One variant. rig: keyword overrides of ``StereoRig.make`` (seed defaults to spec.seed)."""

    name: str
    spec: SessionSpec
    rig: dict = field(default_factory=dict)
    note: str = ""
    group: str = "base"
    reference: str | None = None

    def rig_kwargs(self) -> dict:
        kw = {"seed": self.spec.seed}
        kw.update(self.rig)
        return kw

    def make_rig(self):
        """``StereoRig.make`` with the overrides; ``k2`` (not a make() argument) is set on
        both cameras afterwards: a strong k1 needs a positive k2 to stay monotonic over
        the image (else corner pixels have no preimage and the renderer cannot cast them)."""
        from handrecon.synth.rig import StereoRig

        kw = self.rig_kwargs()
        k2 = kw.pop("k2", None)
        rig = StereoRig.make(**kw)
        if k2 is not None:
            for cam in (rig.left, rig.right):
                cam.dist = cam.dist.copy()
                cam.dist[1] = float(k2)
                cam._ray_cache.clear()
        return rig

    def stamp(self) -> str:
        return json.dumps({"spec": asdict(self.spec), "rig": self.rig_kwargs(), "renderer": renderer_version()},
                          sort_keys=True, default=str)


def base_scenarios() -> list[Scenario]:
    """The original matrix (names and specs unchanged)."""
    base = SessionSpec()
    bg = BackgroundSpec()
    return [
        Scenario("default", base, note="demo session"),
        Scenario("seed1", replace(base, seed=1, background=replace(bg, seed=1)), note="rig+bg seed 1"),
        Scenario("seed2", replace(base, seed=2, background=replace(bg, seed=2)), note="rig+bg seed 2"),
        Scenario("seed3", replace(base, seed=3, background=replace(bg, seed=3)), note="rig+bg seed 3"),
        Scenario("warm", replace(base, palette="warm"), note="orange thumb (skin-like hue)"),
        Scenario("alt", replace(base, palette="alt"), note="alt palette"),
        Scenario("clutter", replace(base, background=replace(bg, n_shapes=60, marker_colored=20)),
                 note="20 marker-coloured shapes"),
        Scenario("moving", replace(base, background=replace(bg, moving=5, moving_speed=8.0)),
                 note="5 moving marker-coloured balls"),
        Scenario("warm_moving", replace(base, palette="warm", background=replace(
            bg, seed=4, n_shapes=60, marker_colored=14, moving=4, moving_speed=8.0)),
                 note="warm + clutter + 4 moving balls"),
        Scenario("dim", replace(base, base_gain=0.45), note="base gain 0.45 (+ drift, dim stretch)"),
        Scenario("fast", replace(base, speed=2.8), note="motion speed 2.8"),
        Scenario("wide", base, rig={"focal_px": 0.8 * 640, "k1": -0.35, "k2": 0.12},
                 note="f=0.8 W, k1 -0.35 (k2 0.12)"),
        Scenario("long", base, rig={"focal_px": 1.5 * 640}, note="f=1.5 W"),
        Scenario("toe5", base, rig={"toe_in_deg": 5.0}, note="toe-in 5 deg"),
        Scenario("hd720", base, rig={"width": 1280, "height": 720}, note="1280x720"),
    ]


def realism_scenarios() -> list[Scenario]:
    """What real takes add (see the module docstring)."""
    base = SessionSpec(rigid_palm=True)  # palm and forearm drawn from the palm's pose
    bg = BackgroundSpec()

    def photo(name: str, seed: int, **kw) -> BackgroundSpec:
        return replace(bg, seed=seed, photo=name, **kw)

    still = replace(base, occlusion=None)
    look = LookalikeSpec(seed=3)
    timed = replace(base, timing=CameraTiming())
    moving = replace(base, palm_motion=PalmMotion(seed=2))
    R = "realism"
    return [
        # Real photographs behind the hand.
        Scenario("photo_coffee", replace(base, seed=5, background=photo("coffee", 5)), group=R,
                 note="photo: coffee cup, wood (red/orange)"),
        Scenario("photo_market", replace(base, seed=6, background=photo("market", 6)), group=R,
                 note="photo mosaic, every hue"),
        Scenario("photo_shelf", replace(base, seed=7, background=photo("shelf", 7, photo_panels=2,
                                                                       defocus_px=1.0)), group=R,
                 note="photo shelf + 2 photo panels at 600-900 mm, wall defocused"),
        Scenario("photo_fabric_alt", replace(base, seed=8, palette="alt", background=photo("fabric", 8)),
                 group=R, note="tinted textures, alt palette"),
        Scenario("photo_dim", replace(base, seed=9, base_gain=0.45, background=photo("astronaut", 9)), group=R,
                 note="photo (skin, red, blue) in a dim room (gain 0.45)"),
        Scenario("photo_fast", replace(base, seed=10, speed=2.8, background=photo("posters", 10)), group=R,
                 note="photo posters, motion speed 2.8"),
        # Objects of the markers' colours one to four finger widths from the hand.
        Scenario("look_same", replace(still, lookalikes=look), group=R,
                 note="look-alikes at the hand's depth, markers visible"),
        Scenario("look_same_hidden", replace(base, lookalikes=look), group=R,
                 note="look-alikes at the hand's depth, index hidden f95-106"),
        Scenario("look_behind", replace(still, lookalikes=replace(look, depth="behind")), group=R,
                 note="look-alikes 80-250 mm behind the hand, markers visible"),
        Scenario("look_behind_hidden", replace(base, lookalikes=replace(look, depth="behind")), group=R,
                 note="look-alikes behind the hand, index hidden f95-106"),
        Scenario("look_posters", replace(base, lookalikes=replace(look, kinds=("poster", "ball"), depth="behind")),
                 group=R, note="posters of each colour on the wall + balls behind the hand, index hidden"),
        Scenario("look_photo", replace(base, seed=11, lookalikes=replace(look, seed=11, depth="both"),
                                       background=photo("coffee", 11)), group=R,
                 note="look-alikes at and behind the hand's depth on a photo, index hidden"),
        # Free-running cameras (truth at the left camera's time).
        Scenario("sync", timed, group=R, note="in sync, timestamps.csv (the timing scenarios' reference)"),
        Scenario("late25", replace(timed, timing=CameraTiming(0.25)), group=R, reference="sync",
                 note="right view 0.25 frame late"),
        Scenario("late50", replace(timed, timing=CameraTiming(0.5)), group=R, reference="sync",
                 note="right view 0.5 frame late"),
        Scenario("early30", replace(timed, timing=CameraTiming(-0.3)), group=R, reference="sync",
                 note="right view 0.3 frame early"),
        Scenario("drift50", replace(timed, timing=CameraTiming(0.0, 0.5)), group=R, reference="sync",
                 note="right view 0 -> 0.5 frame late over the take"),
        Scenario("drift50_nots", replace(timed, timing=CameraTiming(0.0, 0.5, timestamps=False)), group=R,
                 reference="sync", note="drifting 0 -> 0.5 frame, no timestamps.csv"),
        Scenario("late25_clock", replace(timed, timing=CameraTiming(0.25, clock_offset_s=0.8, jitter_ms=0.3)),
                 group=R, reference="sync", note="0.25 frame late, clocks 0.8 s apart, 0.3 ms stamp jitter"),
        # Exposure blur (references: the same takes sharp; "sync" renders the frames "blur" would sharp).
        Scenario("blur", replace(base, exposure=ExposureSpec(0.6, 5)), group=R, reference="sync",
                 note="exposure 0.6 frame (20 ms), 5 sub-frames"),
        Scenario("sharp_fast", replace(base, speed=2.8), group=R, note="fast, sharp (reference)"),
        Scenario("blur_fast", replace(base, speed=2.8, exposure=ExposureSpec(0.5, 5, defocus_px=1.0)), group=R,
                 reference="sharp_fast", note="speed 2.8, exposure 0.5 frame, lens defocus 1 px"),
        # The whole hand moves.
        Scenario("palm_move", moving, group=R, note="palm moves (<=40 mm, <=20 deg), no palm marker"),
        Scenario("palm_move_1", replace(moving, palm_markers=1), group=R,
                 note="palm moves, a marker below the knuckles"),
        Scenario("palm_move_3", replace(moving, palm_markers=3), group=R,
                 note="palm moves, knuckle + wrist + edge markers"),
        # Pinches (issue 17's events): thumb on index, then on middle.
        Scenario("pinch", replace(base, occlusion=None, pinch=(("index", 40, 20), ("middle", 100, 20))),
                 group=R, note="thumb meets index f40-59, middle f100-119"),
        # All of it at once, like a take from a room.
        Scenario("room", replace(base, seed=12, palette="warm",
                                 background=photo("market", 12, photo_panels=1, defocus_px=0.8),
                                 lookalikes=LookalikeSpec(seed=12, depth="both"),
                                 timing=CameraTiming(0.3, 0.2, jitter_ms=0.3), exposure=ExposureSpec(0.4, 3),
                                 palm_motion=PalmMotion(seed=12)), group=R,
                 note="photo + panel, look-alikes, 0.3->0.5 frame late, blur, moving palm, warm"),
    ]


def reseeded(scn: Scenario, offset: int) -> Scenario:
    """``scn`` rendered anew with every seed moved by ``offset`` (the rig's jitter, the
    photo's crop, the look-alikes' places, the motions; named ``<name>_s<offset>``): the
    same conditions in takes no figure was looked at on. Its reference, if any, is
    dropped (the reference's re-render is another take)."""
    sp = scn.spec
    kw: dict = {"seed": sp.seed + offset}
    for key in ("background", "lookalikes", "palm_motion"):
        part = getattr(sp, key)
        if part is not None and hasattr(part, "seed"):
            kw[key] = replace(part, seed=part.seed + offset)
    rig = dict(scn.rig)
    if "seed" in rig:
        rig["seed"] = rig["seed"] + offset
    return replace(scn, name=f"{scn.name}_s{offset}", spec=replace(sp, **kw), rig=rig, reference=None)


QUICK = ("default", "warm", "moving", "photo_market", "late50", "palm_move_1")


def scenarios(quick: bool = False, group: str | None = None) -> list[Scenario]:
    """The matrix: both groups (``group``: only "base" or "realism"); ``quick``: a
    subset of each (default, warm, moving clutter; a photo, a late camera, a moving palm)."""
    out = base_scenarios() + realism_scenarios()
    if group is not None:
        out = [s for s in out if s.group == group]
    if quick:
        out = [s for s in out if s.name in QUICK]
    return out
