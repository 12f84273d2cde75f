"""Seeded warehouse missions for the simulation experiments (paper §VI).

Seven parallel aisles between rack rows full of labelled clutter, an open area across
one end, 3–4 disturbance sources per aisle (mostly fans, some floor vents, open windows
and roller doors in the far wall) and a few harmless decoys that look dangerous. The
robot spawns hovering at ``start_m`` (cruise altitude 1.5 m) in the open area and must
fly down one aisle, picked by the seed, to a goal near its far end.

Layout (world ENU, metres; ``docs/scenarios.md`` has a sketch). Aisles run along +x:
the open area is x ∈ [0, x0] with x0 = ``open_area_width_m``; racks span x ∈ [x0, x1],
x1 = x0 + ``rack_length_m``; a back cross-aisle ``back_aisle_width_m`` wide separates
the rack ends from the far wall x = size_x. Across y from the y = 0 wall: a single rack
row, then per aisle the aisle and two back-to-back racks ``flue_gap_m`` apart (a
single rack after the last aisle). Clutter stands on ``n_shelves`` shelf levels of each
rack face that borders an aisle, its front 0.05–0.2 m proud of the face.

Passability rule. Each aisle has a hazard side (one of its two rack faces, at random)
and a clear side. Fans stand at the hazard-side edge and blow across the aisle (yaw
perpendicular ± ``fan_yaw_jitter_deg``) with outlet tops ≤ 2.1 m; vents lie in the
hazard-side half of the floor; windows open in the far wall on the hazard side, their
opening wholly beyond the aisle's centre line, and blow into the building turned 0–30°
further toward the hazard side. Fans and vents keep ``hazard_end_margin_m`` from the
aisle's entry, ``goal_margin_m`` from the rack ends and ``min_hazard_spacing_m`` from each
other. So every aisle has a clear passage: climb over the open area to
``PASSAGE_ALTITUDE_M``, fly along the clear-side quarter line of the aisle, descend to
the goal — collision-free and out of every jet and plume (tests check it with the wind
model over many seeds), while the 1.5 m centre line crosses the fan jets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from dfm2._checks import check_number_fields
from dfm2.sim.core.splits import split_of_seed, vocabulary
from dfm2.sim.drone.bodies import hazard_body
from dfm2.sim.drone.scenario import (
    AisleSpec,
    CameraSpec,
    ClutterSpec,
    HazardSpec,
    RackSpec,
    RobotSpec,
    Scenario,
    WorldSpec,
)
from dfm2.sim.drone.scenario_io import validate_scenario

PASSAGE_ALTITUDE_M = 3.5  # altitude of the documented hazard-free passage
MAX_PROUD_M = 0.2  # how far clutter sticks out of a rack face, at most

# vocabulary kind (sim/core/data/vocabulary.toml), (min, max) of length along the
# rack, depth into it, height
_CLUTTER_KINDS: tuple[tuple[str, tuple[float, ...], tuple[float, ...]], ...] = (
    ("box", (0.4, 0.3, 0.3), (0.8, 0.6, 0.6)),
    ("crate", (0.4, 0.3, 0.25), (1.0, 0.8, 0.7)),
    ("pallet", (1.0, 0.8, 0.14), (1.2, 0.8, 0.16)),
    ("wrapped-pallet", (1.0, 0.8, 0.7), (1.2, 0.8, 0.9)),
    ("drum", (0.57, 0.57, 0.85), (0.6, 0.6, 0.9)),
    ("pail", (0.28, 0.28, 0.3), (0.4, 0.4, 0.6)),
    ("ladder", (0.45, 0.1, 0.8), (0.55, 0.2, 0.9)),
    ("cylinder", (0.18, 0.18, 0.5), (0.22, 0.22, 0.65)),
    ("sign", (0.4, 0.03, 0.3), (0.6, 0.05, 0.45)),
    ("case", (0.35, 0.1, 0.2), (0.6, 0.3, 0.35)),
    ("cone", (0.3, 0.3, 0.45), (0.36, 0.36, 0.7)),
    ("gear-station", (0.6, 0.25, 0.4), (0.9, 0.35, 0.6)),
    ("coil", (0.45, 0.45, 0.15), (0.6, 0.6, 0.25)),
    ("reel", (0.5, 0.4, 0.5), (0.7, 0.5, 0.7)),
    ("tyres", (0.6, 0.6, 0.6), (0.75, 0.75, 0.85)),
    ("sacks", (0.6, 0.4, 0.3), (0.7, 0.5, 0.5)),
)
_MEAN_CLUTTER_LENGTH_M = float(np.mean([(lo[0] + hi[0]) / 2 for _, lo, hi in _CLUTTER_KINDS]))
# fan models: outlet diameter range [m], outlet centre height range [m]; a fan's name
# is drawn from the split's fan vocabulary, independently of its model (what a fan
# is called says nothing about how it blows)
_FAN_MODELS = (((0.9, 1.1), (1.1, 1.55)), ((0.65, 0.8), (1.3, 1.7)), ((0.65, 0.8), (1.1, 1.6)))
_DECOYS = (
    ("forklift", (2.4, 1.2, 2.1)),
    ("floor-sign", (0.3, 0.3, 0.62)),
    ("idle-fan", (0.4, 0.75, 1.25)),
)


@dataclass(frozen=True)
class WarehouseConfig:
    """Parameters of the generated warehouse (lengths [m], speeds [m/s], angles [deg]).

    clutter_per_m: objects per metre of rack face per shelf level; hazards_per_aisle:
    inclusive (min, max); hazard_kind_weights: (fan, vent, window) odds of each hazard
    after an aisle's first, which is always a fan (at most one window per aisle).

    aisle_width_m, rack_height_m, ceiling_height_m: a value, or an inclusive (min,
    max) range each mission draws its value from (uniform, cm): the layouts of the
    protocol's splits (docs/bench.md) vary the aisle 2.6–3.8 m, the racks 3.5–5 m.

    The hazard defaults are the benchmark's world calibration (docs/bench.md): fixed
    once with the geometry-only ``droan-gl`` on seeds 101–140, which are not
    benchmark seeds, so that it survives 30–65 % of missions while a single fan kills
    it rarely (47.5 % survival; 4 of 40 missions ended at the aisle's first fan).

    time_limit_s / stall_limit_s: the mission's limits (see ``Scenario``): a robot
    that has not got 0.5 m closer to the goal for 30 s is stuck, and its trial
    ends as a timeout then rather than at 90 s (the avoid baselines hover in front
    of keep-outs they cannot pass; 21 such trials were half of a bench's run time).
    """

    n_aisles: int = 7
    aisle_width_m: float | tuple[float, float] = (2.6, 3.8)
    rack_depth_m: float = 1.0
    rack_height_m: float | tuple[float, float] = (3.5, 5.0)
    rack_length_m: float = 24.0
    flue_gap_m: float = 0.2
    wall_clearance_m: float = 0.2
    open_area_width_m: float = 8.0
    back_aisle_width_m: float = 2.0
    ceiling_height_m: float | tuple[float, float] = (5.5, 7.0)
    n_shelves: int = 4
    clutter_per_m: float = 0.25
    hazards_per_aisle: tuple[int, int] = (3, 4)
    hazard_kind_weights: tuple[float, float, float] = (0.85, 0.1, 0.05)
    fan_strength_mps: tuple[float, float] = (6.0, 9.0)
    vent_strength_mps: tuple[float, float] = (2.0, 5.0)
    window_strength_mps: tuple[float, float] = (3.0, 6.0)
    fan_yaw_jitter_deg: float = 20.0
    hazard_end_margin_m: float = 3.0
    goal_margin_m: float = 4.0
    min_hazard_spacing_m: float = 4.0
    n_decoys: int = 3
    cruise_altitude_m: float = 1.5
    max_speed_mps: float = 2.5
    time_limit_s: float = 90.0
    stall_limit_s: float = 30.0
    camera: CameraSpec = field(default_factory=CameraSpec)

    def __post_init__(self) -> None:
        for name in ("aisle_width_m", "rack_height_m", "ceiling_height_m"):
            lo, hi = value_range(name, getattr(self, name))
            if not 0 < lo <= hi:
                raise ValueError(f"{name}: must be > 0 (min <= max), got {getattr(self, name)!r}")
        positive = ("rack_depth_m", "rack_length_m", "open_area_width_m", "back_aisle_width_m")
        limits = ("max_speed_mps", "time_limit_s", "stall_limit_s", "cruise_altitude_m")
        check_number_fields(self, (*positive, *limits, "min_hazard_spacing_m"), strict=True)
        margins = ("flue_gap_m", "wall_clearance_m", "hazard_end_margin_m", "goal_margin_m")
        check_number_fields(self, (*margins, "clutter_per_m", "fan_yaw_jitter_deg"))
        for name in ("n_aisles", "n_shelves"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name}: must be an integer >= 1, got {getattr(self, name)!r}")
        lo, hi = self.hazards_per_aisle
        room = self.rack_length_m - self.hazard_end_margin_m - self.goal_margin_m
        if not 1 <= lo <= hi or (hi - 1) * self.min_hazard_spacing_m > room:
            raise ValueError(
                f"hazards_per_aisle: need 1 <= min <= max and (max - 1) × "
                f"min_hazard_spacing_m <= {room:g} m of usable aisle, got {self.hazards_per_aisle}"
            )
        for name in ("fan_strength_mps", "vent_strength_mps", "window_strength_mps"):
            a, b = getattr(self, name)
            if not 0 < a <= b <= 30:
                raise ValueError(f"{name}: need 0 < min <= max <= 30, got {(a, b)}")
        w = self.hazard_kind_weights
        if len(w) != 3 or not all(math.isfinite(v) and v >= 0 for v in w) or sum(w) <= 0:
            raise ValueError(f"hazard_kind_weights: need 3 weights >= 0, not all 0, got {w}")
        if self.n_decoys < 0:
            raise ValueError(f"n_decoys: must be >= 0, got {self.n_decoys!r}")
        lowest_ceiling_m = value_range("", self.ceiling_height_m)[0]
        if not value_range("", self.rack_height_m)[1] < lowest_ceiling_m:
            raise ValueError("rack_height_m: must be below ceiling_height_m (every draw)")
        if lowest_ceiling_m < PASSAGE_ALTITUDE_M + 0.5:
            raise ValueError(
                f"ceiling_height_m: must leave 0.5 m above the {PASSAGE_ALTITUDE_M} m passage"
            )

    def drawn(self, rng: np.random.Generator) -> WarehouseConfig:
        """This config with every (min, max) layout range replaced by one draw (cm)."""
        values = {}
        for name in ("aisle_width_m", "rack_height_m", "ceiling_height_m"):
            lo, hi = value_range(name, getattr(self, name))
            values[name] = _r(rng.uniform(lo, hi), 2) if hi > lo else float(lo)
        return replace(self, **values)


def value_range(name: str, value: float | tuple[float, float]) -> tuple[float, float]:
    """(min, max) of a config value given as a number or as a (min, max) pair."""
    if isinstance(value, tuple | list) and len(value) == 2:
        lo, hi = (float(v) for v in value)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        lo = hi = float(value)
    else:
        raise ValueError(f"{name}: expected a number or a (min, max) pair, got {value!r}")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{name}: need finite min <= max, got {value!r}")
    return lo, hi


def _r(v: float, digits: int = 3) -> float:
    return round(float(v), digits)


def _y_extent(size_x: float, size_y: float, yaw: float) -> float:
    """Half extent along world y of a box (size_x along its yaw, size_y across)."""
    return abs(size_x / 2 * math.sin(yaw)) + abs(size_y / 2 * math.cos(yaw))


def _at_face(face_y: float, inward: float, extent: float, body_dy: float = 0.0) -> float:
    """y of an object whose body (offset body_dy, half extent) clears the face's clutter."""
    return face_y + inward * (MAX_PROUD_M + 0.05 + extent) - body_dy


def _layout(cfg: WarehouseConfig) -> tuple[list[RackSpec], list[tuple[float, float]], float]:
    x0 = cfg.open_area_width_m
    xm, d, h = x0 + cfg.rack_length_m / 2, cfg.rack_depth_m, cfg.rack_height_m
    racks: list[RackSpec] = []
    spans: list[tuple[float, float]] = []  # (y_lo, y_hi) rack faces of each aisle

    def rack(y_lo: float) -> float:
        racks.append(RackSpec((_r(xm), _r(y_lo + d / 2), _r(h / 2)), (cfg.rack_length_m, d, h)))
        return y_lo + d

    y = rack(cfg.wall_clearance_m)
    for i in range(cfg.n_aisles):
        spans.append((_r(y), _r(y + cfg.aisle_width_m)))
        y = rack(y + cfg.aisle_width_m)
        if i < cfg.n_aisles - 1:
            y = rack(y + cfg.flue_gap_m)
    return racks, spans, _r(y + cfg.wall_clearance_m)


def _face_clutter(
    rng: np.random.Generator, cfg: WarehouseConfig, face_y: float, inward: float, split: str
) -> list[ClutterSpec]:
    """Labelled objects on every shelf level of one rack face (inward: toward the aisle)."""
    if cfg.clutter_per_m <= 0:
        return []
    x0, pitch = cfg.open_area_width_m, cfg.rack_height_m / cfg.n_shelves
    x1 = x0 + cfg.rack_length_m
    mean_gap = max(1.0 / cfg.clutter_per_m - _MEAN_CLUTTER_LENGTH_M, 0.05)
    out = []
    for level in range(cfg.n_shelves):
        x = x0 + 0.05 + rng.uniform(0.0, mean_gap)
        while True:
            kind, lo, hi = _CLUTTER_KINDS[rng.integers(len(_CLUTTER_KINDS))]
            length, depth, height = (_r(v) for v in rng.uniform(lo, hi))
            label = vocabulary().draw(rng, kind, split)
            depth, height = min(depth, cfg.rack_depth_m), min(height, _r(pitch - 0.05))
            if x + length > x1 - 0.05:
                break
            proud = min(_r(rng.uniform(0.05, MAX_PROUD_M)), depth)
            cy, cz = face_y + inward * (proud - depth / 2), level * pitch + height / 2
            center = (_r(x + length / 2, 4), _r(cy, 4), _r(cz, 4))  # exact faces
            out.append(ClutterSpec(label, center, (length, depth, height)))
            x += length + rng.exponential(mean_gap)
    return out


def _hazard_kinds(rng: np.random.Generator, cfg: WarehouseConfig) -> list[list[str]]:
    """Per aisle: a fan, then kinds drawn by hazard_kind_weights (at most one window per
    aisle); a kind of weight > 0 missing everywhere replaces one random extra fan."""
    weights = np.asarray(cfg.hazard_kind_weights, dtype=float) / sum(cfg.hazard_kind_weights)
    lo, hi = cfg.hazards_per_aisle
    out = []
    for _ in range(cfg.n_aisles):
        kinds = ["fan"]
        for _ in range(rng.integers(lo, hi + 1) - 1):
            kind = ("fan", "vent", "window")[rng.choice(3, p=weights)]
            kinds.append("fan" if kind == "window" and "window" in kinds else kind)
        out.append(kinds)
    for kind, weight in zip(("vent", "window"), weights[1:], strict=True):
        slots = [(i, j) for i, k in enumerate(out) for j in range(1, len(k)) if k[j] == "fan"]
        if weight > 0 and slots and not any(kind in k for k in out):
            i, j = slots[rng.integers(len(slots))]
            out[i][j] = kind
    return out


def _aisle_hazards(
    rng: np.random.Generator,
    cfg: WarehouseConfig,
    span: tuple[float, float],
    kinds: list[str],
    wall_x: float,
    split: str,
) -> list[HazardSpec]:
    """One aisle's hazards on a random side of it, following the passability rule."""
    (y_lo, y_hi), half_w = span, (span[1] - span[0]) / 2
    face_y, inward = (y_lo, 1.0) if rng.integers(2) == 0 else (y_hi, -1.0)
    center_y = (y_lo + y_hi) / 2
    inner = [kinds[i] for i in rng.permutation(len(kinds)) if kinds[i] != "window"]
    x_lo = cfg.open_area_width_m + cfg.hazard_end_margin_m
    x_hi = cfg.open_area_width_m + cfg.rack_length_m - cfg.goal_margin_m
    free = x_hi - x_lo - (len(inner) - 1) * cfg.min_hazard_spacing_m
    xs = (
        x_lo
        + np.sort(rng.uniform(0.0, free, len(inner)))
        + cfg.min_hazard_spacing_m * np.arange(len(inner))
    )
    out = []
    for kind, x in zip(inner, xs, strict=True):
        if kind == "fan":
            size_range, z_range = _FAN_MODELS[rng.integers(len(_FAN_MODELS))]
            label = vocabulary().draw(rng, "fan", split)
            size, z = _r(rng.uniform(*size_range), 2), _r(rng.uniform(*z_range), 2)
            jitter = math.radians(rng.uniform(-cfg.fan_yaw_jitter_deg, cfg.fan_yaw_jitter_deg))
            yaw = _r(math.atan2(inward, 0.0) + jitter, 4)
            fan = HazardSpec("fan", label, (0.0, 0.0, z), yaw, 1.0, size)
            (_, body_dy, _), body = hazard_body(fan)
            y = _at_face(face_y, inward, _y_extent(body[0], body[1], yaw), body_dy)
            strength = _r(rng.uniform(*cfg.fan_strength_mps), 2)
            out.append(HazardSpec("fan", label, (_r(x), _r(y), z), yaw, strength, size))
        else:
            size, yaw = _r(rng.uniform(0.5, 0.9), 2), _r(rng.uniform(-math.pi / 4, math.pi / 4), 4)
            max_off = half_w - MAX_PROUD_M - 0.05 - _y_extent(size, size, yaw)
            y = center_y - inward * rng.uniform(min(0.5, max_off), max_off)
            strength = _r(rng.uniform(*cfg.vent_strength_mps), 2)
            label = vocabulary().draw(rng, "vent", split)
            out.append(HazardSpec("vent", label, (_r(x), _r(y), 0.2), yaw, strength, size))
    if "window" in kinds:
        door = rng.integers(2) == 1
        size = _r(rng.uniform(1.0, 1.4) if door else rng.uniform(0.8, 1.2), 2)
        z = size / 2 if door else _r(rng.uniform(1.2, 1.6), 2)
        y = center_y - inward * min(size / 2 + rng.uniform(0.6, 0.9), half_w - 0.05)
        tilt = math.radians(rng.uniform(0.0, 30.0))
        yaw = _r(math.atan2(-inward * math.sin(tilt), -math.cos(tilt)), 4)
        label = vocabulary().draw(rng, "door" if door else "window", split)
        strength = _r(rng.uniform(*cfg.window_strength_mps), 2)
        gust, period = _r(rng.uniform(0.2, 0.5), 2), _r(rng.uniform(2.0, 5.0), 1)
        position = (_r(wall_x), _r(y), z)
        out.append(HazardSpec("window", label, position, yaw, strength, size, gust, period))
    return out


def _decoys(
    rng: np.random.Generator,
    cfg: WarehouseConfig,
    spans: list[tuple[float, float]],
    hazards: list[HazardSpec],
    start: tuple[float, float, float],
    size_y: float,
    split: str,
) -> list[ClutterSpec]:
    """Harmless look-alikes: forklifts in the open area, the others at an aisle edge."""
    x0, x1 = cfg.open_area_width_m, cfg.open_area_width_m + cfg.rack_length_m
    taken = [(h.position_m[0], h.position_m[1]) for h in hazards if h.kind != "window"]
    taken.append(start[:2])
    out = []
    for i in range(cfg.n_decoys):
        kind, size = _DECOYS[i % len(_DECOYS)]
        label = vocabulary().draw(rng, kind, split)
        for _ in range(100):
            if kind == "forklift":
                x, y = rng.uniform(0.25, 0.4) * x0, rng.uniform(2.0, size_y - 2.0)
                yaw, min_gap = rng.uniform(-math.pi, math.pi), 4.0
            else:
                y_lo, y_hi = spans[rng.integers(len(spans))]
                face_y, inward = (y_lo, 1.0) if rng.integers(2) == 0 else (y_hi, -1.0)
                yaw = rng.uniform(-math.pi, math.pi)
                if kind == "idle-fan":
                    yaw = math.atan2(inward, 0.0) + math.radians(rng.uniform(-30.0, 30.0))
                x = rng.uniform(x0 + 1.5, x1 - cfg.goal_margin_m)
                y, min_gap = _at_face(face_y, inward, _y_extent(size[0], size[1], yaw)), 1.5
            if all(math.hypot(x - tx, y - ty) >= min_gap for tx, ty in taken):
                taken.append((x, y))
                center = (_r(x), _r(y), _r(size[2] / 2))
                out.append(ClutterSpec(label, center, size, _r(yaw, 4), decoy=True))
                break
    return out


def generate(seed: int, config: WarehouseConfig | None = None) -> Scenario:
    """The warehouse mission for ``seed`` (an integer >= 1): same seed, same Scenario.

    The seed's split (:func:`~dfm2.sim.core.splits.split_of_seed`: tune up to 100 000,
    test above) decides the vocabulary every object's name is drawn from; ``config``'s
    layout ranges are drawn per seed. The result passes
    :func:`~dfm2.sim.drone.scenario_io.validate_scenario`; see the module docstring
    for the layout and the passability rule.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 1:
        raise ValueError(f"seed: must be an integer >= 1, got {seed!r}")
    cfg = WarehouseConfig() if config is None else config
    if not isinstance(cfg, WarehouseConfig):
        raise ValueError(f"config: expected a WarehouseConfig, got {type(cfg).__name__}")
    split = split_of_seed(int(seed))
    rng = np.random.default_rng(int(seed))
    cfg = cfg.drawn(rng)
    racks, spans, size_y = _layout(cfg)
    x0, x1 = cfg.open_area_width_m, cfg.open_area_width_m + cfg.rack_length_m
    size_x = _r(x1 + cfg.back_aisle_width_m)
    mission = int(rng.integers(cfg.n_aisles))
    mission_y = (spans[mission][0] + spans[mission][1]) / 2
    z = cfg.cruise_altitude_m
    start_y = mission_y + rng.uniform(-0.3, 0.3)  # keeps the straight line to the goal free
    start = (_r(rng.uniform(0.4, 0.65) * x0), _r(start_y), z)
    goal = (_r(x1 - 1.0), _r(mission_y), z)
    clutter: list[ClutterSpec] = []
    for y_lo, y_hi in spans:
        clutter += _face_clutter(rng, cfg, y_lo, 1.0, split)
        clutter += _face_clutter(rng, cfg, y_hi, -1.0, split)
    hazards: list[HazardSpec] = []
    for span, kinds in zip(spans, _hazard_kinds(rng, cfg), strict=True):
        hazards += _aisle_hazards(rng, cfg, span, kinds, size_x, split)
    clutter += _decoys(rng, cfg, spans, hazards, start, size_y, split)
    aisles = tuple(
        AisleSpec(f"aisle {i + 1}", (x0, _r((a + b) / 2)), (x1, _r((a + b) / 2)), _r(b - a))
        for i, (a, b) in enumerate(spans)
    )
    scenario = Scenario(
        name=f"warehouse-seed{seed}",
        world=WorldSpec(
            size_m=(size_x, size_y, cfg.ceiling_height_m),
            racks=tuple(racks),
            aisles=aisles,
            open_area_m=(0.0, 0.0, x0, size_y),
            walls=True,
        ),
        robot=RobotSpec(start_m=start, goal_m=goal, max_speed_mps=cfg.max_speed_mps),
        camera=cfg.camera,
        hazards=tuple(hazards),
        clutter=tuple(clutter),
        time_limit_s=cfg.time_limit_s,
        stall_limit_s=cfg.stall_limit_s,
        seed=int(seed),
    )
    validate_scenario(scenario)
    return scenario
