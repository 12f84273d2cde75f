"""The simulated perception model: simulator truth in, a robot's perception out.

:class:`SimulatedPerception` is what the agent gets in the simulator in place of a
real dense encoder and open-vocabulary detector. It implements both interfaces
(:class:`~dfm2.perception.DenseLanguageEncoder`, :class:`~dfm2.perception.ObjectDetector`)
on camera frames that carry only what a robot has; the truth behind each frame —
which object every pixel shows — it reads from the world's
:class:`~dfm2.sim.core.truth.SceneTruth` by the frame's capture time. Per frame
(:class:`PerceptionModelConfig` has the numbers):

1. every object in view is *missed* with a probability rising with distance,
   falling pixel area and occlusion — its pixels then look like nothing known;
2. a seen object is *named* by its label, or by a look-alike of its appearance class
   (more often far away and at the edge of the image), and its features lean the
   same way;
3. its mask is eroded or dilated by a few pixels;
4. features are the label's embedding (``names``) or its class's appearance prototype
   plus a fixed per-instance offset (``appearance``), averaged over each patch-sized
   cell (cells on a boundary mix both objects), blurred across cells, sprinkled with
   spurious look-alike cells, noised and normalised.

The draws of a frame depend on (seed, its label image, t_s) only, so the same seed
gives the same perception, and the features and the detections of a frame agree.
What stays fixed over an episode (box corners, appearance features, class prototypes)
is computed on the episode's first frame; the per-view arithmetic, vectorised over
objects, is in :mod:`dfm2.sim.perception.views`.
"""

from __future__ import annotations

import math
import zlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor.buffer import Frame
from dfm2.perception.base import DenseFeatures, DenseLanguageEncoder
from dfm2.perception.objects import DetectedObject, ObjectDetector
from dfm2.perception.text import (
    MINILM_DIM,
    MINILM_MODEL_NAME,
    MiniLMTextEmbedder,
    minilm_text_embedder,
)
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.perception.catalogue import (
    AppearanceClass,
    appearance_class,
    class_prototypes,
    classes_of,
)
from dfm2.sim.perception.config import PRESETS, PerceptionModelConfig
from dfm2.sim.perception.kernels import cell_counts, index_boxes
from dfm2.sim.perception.noise import noisy_unit_rows
from dfm2.sim.perception.views import (
    LabelIndex,
    blur_cells,
    box_corners,
    confusion_probability,
    detection_probability,
    jittered,
    label_index,
    object_stats,
)

_VIEW_CACHE = 64  # frames whose perception is kept (the slow loop revisits recent frames)


class _DeferredFeatures(DenseFeatures):
    """The :class:`DenseFeatures` of a view, its (h, w, D) grid computed when first
    read: ``weights @ table`` (cell weights (h·w, R) over R looks (R, D)), plus the
    per-frame noise drawn from ``noise_seed`` (as the former label encoder drew it),
    normalised. A frame's grid is the same whenever it is read (its draws depend on
    the frame alone); a frame whose grid nobody reads (the fast loop's, while the
    danger library is empty) costs none of this."""

    def __init__(
        self,
        weights: NDArray[np.float32],
        table: NDArray[np.float32],
        noise_seed: tuple[int, int, int] | None,
        noise_std: float,
        grid: tuple[int, int],
        stride_px: int,
        image_shape: tuple[int, int],
    ) -> None:
        object.__setattr__(self, "_inputs", (weights, table, noise_seed, noise_std, grid))
        object.__setattr__(self, "_grid", None)
        object.__setattr__(self, "stride_px", stride_px)
        object.__setattr__(self, "image_shape", image_shape)

    @property  # type: ignore[override]
    def features(self) -> NDArray[np.float32]:
        """(h, w, D) float32, L2-normalised along D."""
        if self._grid is None:
            weights, table, noise_seed, noise_std, (h, w) = self._inputs
            feats = weights @ table
            rng = None if noise_seed is None else np.random.default_rng(list(noise_seed))
            noisy_unit_rows(feats, noise_std / math.sqrt(feats.shape[1]), rng)
            object.__setattr__(self, "_grid", feats.reshape(h, w, -1))
            object.__setattr__(self, "_inputs", None)
        return self._grid


@dataclass(frozen=True)
class _View:
    """What perception made of one frame."""

    features: DenseFeatures
    detections: tuple[DetectedObject, ...]


@dataclass
class _Episode:
    """What stays fixed while a truth shows one episode (built on its first frame).

    corners: (B, 8, 3) world corners [m] of the episode's boxes (box b is id b + 2);
    appearance: instance id → its unit appearance feature (D,);
    spurious: the classes a spurious cell may look like and their (C, D) prototypes
    (None until a frame needs them).
    """

    truth: SceneTruth
    number: int
    corners: NDArray[np.float64]
    appearance: dict[int, NDArray[np.float32]] = field(default_factory=dict)
    spurious: tuple[list[AppearanceClass], NDArray[np.float32]] | None = None


def _crc_int64(labels: NDArray[np.integer]) -> int:
    """``zlib.crc32`` of the label image's bytes as C-ordered int64, a block of rows at
    a time (the same crc as of the whole: crc32 runs on; no image-sized copy)."""
    rows = max(1, 4096 // max(1, labels.shape[-1]))
    crc = 0
    for r in range(0, labels.shape[0], rows):
        crc = zlib.crc32(np.ascontiguousarray(labels[r : r + rows], dtype=np.int64), crc)
    return crc


class SimulatedPerception(DenseLanguageEncoder, ObjectDetector):
    """Dense features and detections from the simulator's truth (module docstring).

    Parameters
    ----------
    config: the model (default: the ``realistic`` preset).
    embedder: MiniLM text embedder (default: the process-wide CPU one).
    truth: the world's :class:`SceneTruth` (``world.scene_truth``); may be bound later
        with :meth:`bind`.
    """

    def __init__(
        self,
        config: PerceptionModelConfig | None = None,
        embedder: MiniLMTextEmbedder | None = None,
        truth: SceneTruth | None = None,
    ) -> None:
        self.config = PRESETS["realistic"] if config is None else config
        if not isinstance(self.config, PerceptionModelConfig):
            raise ValueError(f"config: expected PerceptionModelConfig, got {self.config!r}")
        self.embedder = minilm_text_embedder() if embedder is None else embedder
        self.truth = truth
        self._oracle = (self.config, self.config.is_oracle)  # the check is not free
        self._views: OrderedDict[tuple[int, float], _View] = OrderedDict()
        self._episode: _Episode | None = None
        self._prototypes: dict[str, NDArray[np.float32]] = {}  # class name → (D,)
        self._text_rows: dict[str, NDArray[np.float32]] = {}  # text → its (D,) embedding

    def bind(self, truth: SceneTruth) -> None:
        """Read the truth of this world's frames from now on."""
        if not isinstance(truth, SceneTruth):
            raise ValueError(f"truth: expected a SceneTruth, got {type(truth).__name__}")
        self.truth = truth
        self._views.clear()
        self._episode = None

    def forget_views(self) -> None:
        """Drop the kept per-frame perception (not the per-episode caches): the next
        call on any frame perceives it anew, with the same draws."""
        self._views.clear()

    # ------------------------------------------------------------ encoder interface
    @property
    def encoder_id(self) -> str:
        mode = "labels" if self.config.features == "names" else "appearance"
        return f"sim-{mode}/{MINILM_MODEL_NAME}"

    @property
    def embedding_dim(self) -> int:
        return MINILM_DIM

    @property
    def patch_stride_px(self) -> int:
        return int(self.config.stride_px)

    def encode_text(self, texts: Sequence[str]) -> NDArray[np.float32]:
        """(T, 384) float32 unit MiniLM embeddings of ``texts``."""
        return self.embedder.encode(texts)

    def encode_image(self, rgb: NDArray[np.uint8]) -> DenseFeatures:
        """Not possible: raises ``ValueError`` (use :meth:`encode_frame`)."""
        raise ValueError(
            "rgb: the simulated perception model cannot encode a bare RGB image; it reads "
            "the simulator's truth of a camera frame — call encode_frame(frame)"
        )

    def encode_frame(self, frame: Frame) -> DenseFeatures:
        """(ceil(H/s), ceil(W/s), 384) features of a simulated camera frame."""
        return self._view(frame).features

    def detect(self, frame: Frame, features: DenseFeatures | None = None) -> list[DetectedObject]:
        """The objects perception finds in a simulated camera frame."""
        return list(self._view(frame).detections)

    # ------------------------------------------------------------------ the model
    def _view(self, frame: Frame) -> _View:
        if self.truth is None:
            raise ValueError(
                "truth: the simulated perception model is not bound to a world; call "
                "bind(world.scene_truth) (the eval missions do this)"
            )
        key = (self.truth.episode, float(frame.t_s))
        view = self._views.get(key)
        if view is None:
            view = self._perceive(frame, self.truth.labels_at(frame.t_s))
            self._views[key] = view
            while len(self._views) > _VIEW_CACHE:
                self._views.popitem(last=False)
        return view

    def _current_episode(self) -> _Episode:
        """The per-episode cache of the bound truth (rebuilt when its episode changes)."""
        truth = self.truth
        assert truth is not None
        ep = self._episode
        if ep is None or ep.truth is not truth or ep.number != truth.episode:
            ep = self._episode = _Episode(truth, truth.episode, box_corners(truth.boxes))
        return ep

    def _perceive(self, frame: Frame, labels: NDArray[np.int32]) -> _View:
        cfg, truth = self.config, self.truth
        assert truth is not None
        labels = np.asarray(labels)
        H, W = labels.shape
        if frame.rgb.shape[:2] != (H, W):
            raise ValueError(
                f"frame.rgb: shape {frame.rgb.shape[:2]} differs from the truth's {(H, W)}"
            )
        ep = self._current_episode()
        crc = _crc_int64(labels)
        t_bits = int(np.float64(frame.t_s).view(np.uint64))
        rng = np.random.default_rng([int(cfg.seed), crc, t_bits, 1])
        index = label_index(labels)
        ids, U = index.ids, len(index.ids)
        names = [truth.label_names.get(i, "") for i in ids.tolist()]
        seen = np.ones(U, dtype=bool)
        shown = list(names)  # what perception calls each id
        conf = np.ones(U)
        effective, inv = labels, index.inv
        if self._oracle[0] is not cfg:
            self._oracle = (cfg, cfg.is_oracle)
        if not self._oracle[1]:
            K = np.asarray(frame.K, dtype=np.float64)
            pose = truth.camera_pose_at(float(frame.t_s))
            stats = object_stats(index, frame.depth_m, K, pose, ep.corners)
            p_detect = detection_probability(cfg, stats, index.counts)
            u = rng.random((U, 3))
            seen = (u[:, 0] < p_detect) & (ids != 0)
            confused = (u[:, 1] < confusion_probability(cfg, stats)).tolist()
            for k, name in enumerate(names):
                alikes = appearance_class(name).look_alikes if name and confused[k] else ()
                if alikes:
                    shown[k] = alikes[int(u[k, 2] * len(alikes)) % len(alikes)]
            conf = p_detect
            effective, inv = jittered(labels, index, seen, stats.extents, cfg.mask_jitter_px, rng)
        features = self._features(inv, index, names, shown, seen, rng, crc, t_bits)
        detections = []
        seen_list, conf_list = seen.tolist(), conf.tolist()
        # every pixel of id i ≠ 0 in ``effective`` has index k in ``inv`` (blanked ones
        # have ``effective`` 0), so the box of k's pixels holds all of them
        boxes = index_boxes(inv, U).tolist()
        for k, i in enumerate(ids.tolist()):
            r0, r1, c0, c1 = boxes[k]
            if i == 0 or not seen_list[k] or not names[k]:
                continue
            mask = np.zeros((H, W), dtype=bool)  # effective == i, compared in that box
            mask[r0:r1, c0:c1] = effective[r0:r1, c0:c1] == i
            if mask.any():
                detections.append(DetectedObject(shown[k], mask, conf_list[k]))
        return _View(features, tuple(detections))

    def _features(
        self,
        inv: NDArray[np.int64],
        index: LabelIndex,
        names: list[str],
        shown: list[str],
        seen: NDArray[np.bool_],
        rng: np.random.Generator,
        crc: int,
        t_bits: int,
    ) -> DenseFeatures:
        """Cell features of a view; ``inv`` (H, W): index into ``index.ids`` of what
        each pixel shows after the misses and the mask jitter."""
        cfg = self.config
        table = self._table(index.ids, names, shown, seen)  # (U, D), row k for ids[k]
        s = int(cfg.stride_px)
        H, W = inv.shape
        h, w = math.ceil(H / s), math.ceil(W / s)
        U = len(index.ids)
        counts = cell_counts(inv, s, U)  # (h·w, U) pixels of each id in each cell
        share = counts / counts.sum(axis=1, keepdims=True)
        if cfg.spurious_rate > 0:  # spurious looks: more columns of the weights
            hit, pick, protos = self._spurious(h * w, rng)
            weights = np.zeros((h * w, U + len(protos)), np.float32)
            weights[:, :U] = share
            weights[hit, U + pick] = cfg.spurious_strength
            table = np.vstack([table, protos])
        else:
            weights = share.astype(np.float32)
        if cfg.feature_blur_cells > 0:  # linear, so blurring the weights blurs the features
            grid = blur_cells(weights.reshape(h, w, -1), cfg.feature_blur_cells)
            weights = grid.reshape(h * w, -1)
        noise = (int(cfg.seed), crc, t_bits) if cfg.noise_std > 0 else None
        return _DeferredFeatures(weights, table, noise, cfg.noise_std, (h, w), s, (H, W))

    def _table(
        self,
        ids: NDArray[np.integer],
        names: list[str],
        shown: list[str],
        seen: NDArray[np.bool_],
    ) -> NDArray[np.float32]:
        """(U, D) feature of each id in this view (missed and unnamed ids: nothing)."""
        cfg = self.config
        nothing = cfg.nothing_text
        ids_list, seen_list = ids.tolist(), seen.tolist()
        if cfg.features == "names":
            texts = [
                shown[k] if (n and seen_list[k] and i != 0) else nothing
                for k, (i, n) in enumerate(zip(ids_list, names, strict=True))
            ]
            return self.encode_text(texts)
        empty = self._text_row(nothing)
        known = self._current_episode().appearance
        rows = []
        for k, i in enumerate(ids_list):
            if i == 0 or not names[k] or not seen_list[k]:
                rows.append(empty)
                continue
            v = known.get(i)
            if v is None:
                v = self._appearance(i, names[k])
            if shown[k] != names[k] and cfg.confusion_pull > 0:
                v = v + cfg.confusion_pull * self._text_row(shown[k])
                v = v / max(float(np.linalg.norm(v)), 1e-12)
            rows.append(v)
        return np.stack(rows) if rows else np.zeros((0, MINILM_DIM), np.float32)

    def _text_row(self, text: str) -> NDArray[np.float32]:
        """``encode_text([text])[0]``, asked of the embedder once per text (the
        "nothing" look and a confused object's look-alike come up every frame)."""
        v = self._text_rows.get(text)
        if v is None:
            v = self._text_rows[text] = self.encode_text([text])[0]
        return v

    def _prototype(self, c: AppearanceClass) -> NDArray[np.float32]:
        """Unit prototype (D,) of an appearance class (kept per class name)."""
        v = self._prototypes.get(c.name)
        if v is None:
            v = self._prototypes[c.name] = class_prototypes([c], self.encode_text)[0]
        return v

    def _appearance(self, instance_id: int, label: str) -> NDArray[np.float32]:
        """Unit appearance feature of one object: its class prototype plus a fixed
        offset of norm ``instance_spread`` (seeded by the label and the object's box)."""
        assert self.truth is not None
        ep = self._current_episode()
        v = ep.appearance.get(instance_id)
        if v is None:
            proto = self._prototype(appearance_class(label))
            box = self.truth.box_of(instance_id)
            where = [] if box is None else [round(1000 * x) & 0xFFFFFFFF for x in box[0]]
            rng = np.random.default_rng([int(self.config.seed), zlib.crc32(label.encode()), *where])
            d = rng.standard_normal(MINILM_DIM).astype(np.float32)
            v = proto + self.config.instance_spread * d / max(float(np.linalg.norm(d)), 1e-12)
            v = (v / max(float(np.linalg.norm(v)), 1e-12)).astype(np.float32)
            ep.appearance[instance_id] = v
        return v

    def _spurious(
        self, n_cells: int, rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float32]]:
        """The ``spurious_rate`` share of the cells that get the look of one of the
        scene's P classes (strength ``spurious_strength``, added to the cell's own
        look): the cells (N,), the class of each (N,) and the (P, D) prototypes."""
        cfg = self.config
        hit = np.flatnonzero(rng.random(n_cells) < cfg.spurious_rate)
        if not hit.size:
            return hit, hit, np.zeros((0, MINILM_DIM), np.float32)
        ep = self._current_episode()
        if ep.spurious is None:
            names = (n for n in ep.truth.label_names.values() if n not in ("floor",))
            classes = classes_of(names)
            protos = (
                np.stack([self._prototype(c) for c in classes])
                if classes
                else np.zeros((0, MINILM_DIM), np.float32)
            )
            ep.spurious = (classes, protos)
        classes, protos = ep.spurious
        if not classes:
            return hit[:0], hit[:0], protos
        return hit, rng.integers(len(classes), size=hit.size), protos
