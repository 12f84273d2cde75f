"""How two versions of one danger entry combine (a near-duplicate merge, a fleet sync).

The rule, shared by :meth:`DangerLibrary.add_or_merge` and :mod:`dfm2.library.sync`:

* **where and how strongly** — the (field, cause centres) pair travels together (a
  field is defined on its voxels) and comes from the version whose field has more
  samples (:func:`field_samples`);
* **what** — description, embedding, label, signal kind and metadata come from the
  version updated last (``updated_at_s``);
* **how often** — encounter counts add up: each side's encounters since the two last
  agreed (:func:`merged_count`).
"""

from __future__ import annotations

import dataclasses

from dfm2.library.entry import DangerEntry


def field_samples(entry: DangerEntry) -> int:
    """The number of samples behind an entry's field (0 without a field)."""
    return 0 if entry.field is None else int(entry.field.n_samples)


def merged_count(local: int, fleet: int, base: int | None) -> int:
    """The encounter count of two versions that agreed on ``base`` encounters when
    they last synced: ``local + fleet - base`` (each side's new encounters both count),
    never below either side (a side that lost counts, e.g. a file restored from a
    backup, takes the other's); without a common ``base`` (``None``), the larger."""
    if base is None:
        return max(local, fleet)
    return max(local, fleet, local + fleet - base)


def merge_entries(local: DangerEntry, fleet: DangerEntry, base_count: int | None) -> DangerEntry:
    """One entry from two versions of it (same ``entry_id``), by the module's rule; ties
    go to ``fleet``. ``base_count``: the encounter count both held at their last sync
    (see :func:`merged_count`). Deterministic — no clock: ``created_at_s`` is the
    earlier, ``updated_at_s`` the later of the two — so merging a version with itself
    gives it back unchanged."""
    if local.entry_id != fleet.entry_id:
        raise ValueError(
            f"entry_id: cannot merge two different entries ({local.entry_id!r}, {fleet.entry_id!r})"
        )
    if local == fleet:
        return fleet
    newer = local if local.updated_at_s > fleet.updated_at_s else fleet  # type: ignore[operator]
    richer = fleet
    if (field_samples(local), local.updated_at_s) > (field_samples(fleet), fleet.updated_at_s):
        richer = local
    return dataclasses.replace(
        newer,
        field=richer.field,
        cause_centers_m=richer.cause_centers_m,
        encounter_count=merged_count(local.encounter_count, fleet.encounter_count, base_count),
        created_at_s=min(local.created_at_s, fleet.created_at_s),
        updated_at_s=max(local.updated_at_s, fleet.updated_at_s),  # type: ignore[type-var]
    )
