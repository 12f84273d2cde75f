"""Sparse semantic voxel map (paper §IV-A: hotspot pixels are "projected,
voxelized and integrated into the underlying voxel map").

Each voxel (edge ``voxel_size_m``, world ENU) keeps

* ``feature`` (D,): weighted running mean of the dense language features of the
  points that fell in it (not re-normalised; queries normalise),
* ``weight``: the sum of those points' weights, ``hits``: how many points,
* ``stamp``: the stamp of the last integration that touched it,
* ``scores`` (K,): per danger-library entry, the max (default) or weighted running
  mean of the points' similarity to that entry; NaN = never scored. Column k is
  library row k; columns grow when ``entry_scores`` has more of them
  (:meth:`add_entries`) and :meth:`remove_entry` follows a library removal.

Memory: ``D·b + 8 + 4 + 8 + 8 + 1 + 4K (+ 4K in "mean" mode) + 16`` bytes per
voxel with b = 2 (float16, the default) or 4 (float32) — at D = 384, K = 8 about
0.85 kB (float16) or 1.6 kB (float32), i.e. 1.7 GB / 3.2 GB at the default
``max_voxels`` = 2 M. float16 halves the dominant feature term; its 11-bit
mantissa is ample for cosine similarity (mean updates are computed in float32 and
rounded once per integration), so it is the default; float32 storage costs twice
the memory, integrates ~10 % faster and scans ~5x faster (no widening).
Settings: :class:`~dfm2.mapping.semantic_config.SemanticVoxelMapConfig`;
hashing: :mod:`dfm2.mapping.voxel_keys`; storage and eviction:
:mod:`dfm2.mapping.voxel_store`; batch reduction: :mod:`dfm2.mapping.semantic_batch`.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array
from dfm2.mapping.instances import HazardInstance, check_connectivity, split_instances
from dfm2.mapping.semantic_batch import prepare_batch, update_scores
from dfm2.mapping.semantic_config import SemanticVoxelMapConfig, SemanticVoxels, VoxelMatches
from dfm2.mapping.voxel_keys import key_centers, unpack_keys
from dfm2.mapping.voxel_store import VoxelStore

_CHUNK = 32_768  # voxel rows per block in feature updates and scans (bounds temporaries)


class SemanticVoxelMap:
    """Sparse hashed voxels with running-mean language features and hazard scores.

    Parameters
    ----------
    embedding_dim: D, the feature length.
    config: :class:`SemanticVoxelMapConfig`.
    num_entries: initial K (score columns); grows on demand.
    """

    def __init__(
        self, embedding_dim: int, config: SemanticVoxelMapConfig | None = None, num_entries: int = 0
    ) -> None:
        for name, value, low in (
            ("embedding_dim", embedding_dim, 1),
            ("num_entries", num_entries, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name}: must be an int >= {low}, got {value!r}")
        self.config = SemanticVoxelMapConfig() if config is None else config
        if not isinstance(self.config, SemanticVoxelMapConfig):
            raise ValueError(f"config: expected a SemanticVoxelMapConfig, got {config!r}")
        self.embedding_dim = int(embedding_dim)
        c = self.config
        self._store = VoxelStore(c.max_voxels, c.eviction, c.evict_fraction)
        self._store.add_column("feature", (self.embedding_dim,), np.dtype(c.feature_dtype), 0.0)
        self._store.add_column("weight", (), np.float32, 0.0)
        self._k = 0
        self.add_entries(int(num_entries))
        self._calls = 0

    # -- size ------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._store)

    @property
    def num_entries(self) -> int:
        """K, the number of score columns."""
        return self._k

    @property
    def nbytes(self) -> int:
        """Bytes held (column arrays at their current capacity plus the index)."""
        return self._store.nbytes

    @property
    def bytes_per_voxel(self) -> int:
        """Bytes per voxel row at the current K (see the module docstring)."""
        return self._store.bytes_per_row()

    @property
    def version(self) -> int:
        """Counter bumped by every change (for caches)."""
        return self._store.version

    # -- library columns -------------------------------------------------------------------

    def _score_columns(self) -> tuple[str, ...]:
        return ("scores", "score_weight") if self.config.score_reduction == "mean" else ("scores",)

    def add_entries(self, count: int = 1) -> None:
        """Append ``count`` score columns (NaN = not scored yet)."""
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise ValueError(f"count: must be an int >= 0, got {count!r}")
        self._k += int(count)
        self._store.add_column("scores", (self._k,), np.float32, np.nan)
        if self.config.score_reduction == "mean":
            self._store.add_column("score_weight", (self._k,), np.float32, 0.0)

    def remove_entry(self, entry_index: int) -> None:
        """Delete score column ``entry_index`` (mirror of ``DangerLibrary.remove``)."""
        k = self._check_entry(entry_index)
        for name, fill in zip(self._score_columns(), (np.nan, 0.0), strict=False):
            self._store.replace_column(name, np.delete(self._store.column(name), k, axis=1), fill)
        self._k -= 1

    def _check_entry(self, entry_index: int) -> int:
        if isinstance(entry_index, bool) or not isinstance(entry_index, int | np.integer):
            raise ValueError(f"entry_index: must be an int, got {entry_index!r}")
        if not 0 <= entry_index < self._k:
            raise ValueError(f"entry_index: must be in [0, {self._k}), got {entry_index}")
        return int(entry_index)

    # -- integration -----------------------------------------------------------------------

    def integrate(
        self,
        points_world: ArrayLike,
        features: ArrayLike,
        weights: ArrayLike | None = None,
        entry_scores: ArrayLike | None = None,
        stamp: float | None = None,
        feature_index: ArrayLike | None = None,
    ) -> SemanticVoxelMap:
        """Fold N points into their voxels (vectorised; returns ``self``).

        points_world: (N, 3) world points (ENU) [m].
        features: (N, D) float features, or a (P, D) table indexed by ``feature_index``.
        weights: (N,) finite > 0 point weights (default 1).
        entry_scores: (N, K') similarities to library entries; K' > K adds columns,
            K' < K updates the first K' only.
        stamp: update stamp (e.g. time [s]); default: the number of calls so far.
        feature_index: (N,) ints into the rows of ``features`` (e.g.
            :func:`dfm2.perception.backprojection.patch_index`): points sharing a
            (voxel, feature row) pair are summed before the D-wide work.

        Each touched voxel: ``weight += Σw``, ``feature += (Σ w f - Σw · feature) /
        weight`` (weighted running mean, float64 arithmetic), ``hits += count``,
        ``stamp = stamp``, scores by ``config.score_reduction``. Nothing changes if
        an argument is invalid (``ValueError`` naming it).
        """
        c = self.config
        st = self._calls + 1 if stamp is None else stamp
        batch = prepare_batch(
            points_world,
            features,
            weights,
            entry_scores,
            feature_index,
            st,
            dim=self.embedding_dim,
            voxel_size_m=c.voxel_size_m,
            max_voxels=c.max_voxels,
        )
        self._calls += 1
        if batch.n_score_columns > self._k:
            self.add_entries(batch.n_score_columns - self._k)
        if batch.n_points == 0:
            return self
        g = batch.groups
        rows, _ = self._store.upsert(g.keys, batch.stamp, g.counts, "points_world")
        self._update_features(rows, batch.feature_sums, batch.batch_w)
        sw = self._store.column("score_weight") if c.score_reduction == "mean" else None
        update_scores(self._store.column("scores"), sw, rows, batch)
        return self

    def _update_features(
        self, rows: NDArray[np.int64], fsum: np.ndarray, batch_w: NDArray[np.float64]
    ) -> None:
        """mean ← mean + (Σwf − Σw·mean) / (W + Σw), in blocks of rows, float32 arithmetic
        (float16 storage is converted once each way per block; weights stay exact)."""
        weight, feat = self._store.column("weight"), self._store.column("feature")
        W_new = weight[rows].astype(np.float64) + batch_w
        bw32, inv32 = batch_w.astype(np.float32), (1.0 / W_new).astype(np.float32)
        for lo in range(0, rows.size, _CHUNK):  # blocks of voxels bound the temporaries
            sl = slice(lo, lo + _CHUNK)
            r = rows[sl]
            old = feat[r].astype(np.float32, copy=False)
            upd = fsum[sl].astype(np.float32)
            upd -= bw32[sl, None] * old
            upd *= inv32[sl, None]
            upd += old
            feat[r] = upd.astype(feat.dtype, copy=False)  # cast first: scatter is 10x faster
        weight[rows] = W_new

    # -- queries ---------------------------------------------------------------------------

    def voxels(self) -> SemanticVoxels:
        """Copy of every voxel's centre, feature, weight, hits, stamp and scores."""
        rows = self._store.active_rows()
        col = self._store.column
        return SemanticVoxels(
            key_centers(col("keys")[rows], self.config.voxel_size_m),
            col("feature")[rows],
            col("weight")[rows],
            col("hits")[rows],
            col("stamp")[rows],
            col("scores")[rows],
        )

    def centers(self) -> NDArray[np.float64]:
        """(n, 3) centres [m] of every voxel, in row order."""
        rows = self._store.active_rows()
        return key_centers(self._store.column("keys")[rows], self.config.voxel_size_m)

    def entry_scores(self) -> NDArray[np.float32]:
        """(n, K) scores of every voxel (NaN = not scored), rows as :meth:`centers`."""
        return self._store.column("scores")[self._store.active_rows()]

    def query_text_embedding(self, embedding: ArrayLike, threshold: float = 0.0) -> VoxelMatches:
        """Voxels whose mean feature has cosine similarity ≥ ``threshold`` to a (D,)
        embedding (e.g. a text feature). Scans contiguous blocks of rows in float32
        (float16 storage is widened per block: ~1 s per million voxels on one core)."""
        e = as_float_array(embedding, "embedding", ndim=1)
        norm = float(np.linalg.norm(e)) if e.shape == (self.embedding_dim,) else 0.0
        if norm == 0.0:
            raise ValueError(f"embedding: expected a non-zero ({self.embedding_dim},) vector")
        e32 = (e / norm).astype(np.float32)
        feat, alive = self._store.column("feature"), self._store.column("alive")
        hi = self._store.rows_used
        sims = np.empty(hi, np.float32)
        for lo in range(0, hi, _CHUNK):  # blocks of rows, not a loop over voxels
            block = feat[lo : min(lo + _CHUNK, hi)].astype(np.float32, copy=False)
            norms = np.sqrt(np.einsum("ij,ij->i", block, block))
            sims[lo : lo + block.shape[0]] = (block @ e32) / np.maximum(norms, 1e-12)
        rows = np.flatnonzero(alive[:hi] & (sims >= float(threshold)))
        keys = self._store.column("keys")[rows]
        return VoxelMatches(key_centers(keys, self.config.voxel_size_m), sims[rows])

    def _matched(
        self, entry_index: int, threshold: float, best: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Keys and scores of the active voxels scoring ≥ ``threshold`` for the entry
        (and, given ``best``, the active rows' highest score, at least that)."""
        k = self._check_entry(entry_index)
        rows = self._store.active_rows()
        s = self._store.column("scores")[rows, k]
        keep = s >= float(threshold)  # NaN (never scored) fails
        if best is not None:
            keep &= s >= best
        return self._store.column("keys")[rows[keep]], s[keep]

    def _best_scores(self) -> np.ndarray:
        """(active rows,) each active voxel's highest entry score (−inf if unscored)."""
        table = self._store.column("scores")[self._store.active_rows()]
        return np.where(np.isnan(table), -np.inf, table).max(axis=1)

    def voxels_matching(self, entry_index: int, threshold: float) -> NDArray[np.float64]:
        """(M, 3) centres [m] of voxels whose score for ``entry_index`` ≥ ``threshold``."""
        keys, _ = self._matched(entry_index, threshold)
        return key_centers(keys, self.config.voxel_size_m)

    def hazard_instances(
        self,
        entry_index: int | None = None,
        threshold: float = 0.5,
        min_voxels: int = 3,
        connectivity: int = 26,
        exclusive: bool = False,
    ) -> list[HazardInstance]:
        """Connected blobs (``connectivity`` 6/18/26) of ≥ ``min_voxels`` voxels whose
        score for an entry ≥ ``threshold``. ``entry_index=None`` runs every entry in
        turn: a voxel may then belong to instances of several entries, unless
        ``exclusive``, which gives each voxel only to the entry it scores highest for
        (one object, one instance, when several similar entries all match it).
        Ordered by entry, then size (largest first)."""
        check_connectivity(connectivity)
        if int(min_voxels) != min_voxels or min_voxels < 1:
            raise ValueError(f"min_voxels: must be an int >= 1, got {min_voxels!r}")
        entries = range(self._k) if entry_index is None else [self._check_entry(entry_index)]
        out: list[HazardInstance] = []
        best = self._best_scores() if exclusive and self._k > 1 else None  # once for all K
        for k in entries:  # K library entries, not voxels
            keys, s = self._matched(k, threshold, best)
            ijk = unpack_keys(keys)
            centers = (ijk + 0.5) * self.config.voxel_size_m
            out += split_instances(k, ijk, centers, s, int(min_voxels), connectivity)
        return out

    # -- persistence -----------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the map (compact: only held voxels) to an ``.npz`` file; returns the path."""
        path = Path(path)
        state = self._store.state(("feature", "weight", *self._score_columns()))
        meta = {f"config_{k}": np.asarray(v) for k, v in asdict(self.config).items()}
        with path.open("wb") as fh:
            np.savez(
                fh,
                embedding_dim=self.embedding_dim,
                num_entries=self._k,
                calls=self._calls,
                **meta,
                **state,
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> SemanticVoxelMap:
        """Read a map written by :meth:`save` (``ValueError`` naming ``path`` if malformed)."""
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            fields = {k[7:]: data.pop(k).item() for k in list(data) if k.startswith("config_")}
            vmap = cls(
                int(data.pop("embedding_dim")),
                SemanticVoxelMapConfig(**fields),
                int(data.pop("num_entries")),
            )
            vmap._calls = int(data.pop("calls"))
            vmap._store.load_state(data, "path")
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"path: cannot load a SemanticVoxelMap from {path!s} ({exc})"
            ) from None
        return vmap
