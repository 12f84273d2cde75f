"""Versioned store schemas: numbered migration steps applied in order.

A store's schema version is the number of the last migration applied to it. Opening a
store applies the missing steps, oldest first, in one transaction (so a crash leaves the
old version whole); a store at a version this code does not know is refused.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from dfm2.library.base import LibrarySchemaError

Conn = TypeVar("Conn")


@dataclass(frozen=True)
class Migration(Generic[Conn]):
    """Step ``version`` of a schema: ``apply(conn)`` takes a store from ``version - 1``
    (0: empty) to ``version``; ``description`` says what it adds."""

    version: int
    description: str
    apply: Callable[[Conn], None]


def check_migrations(migrations: Sequence[Migration[Conn]]) -> int:
    """The latest version, after checking the steps are numbered 1, 2, … in order."""
    numbers = [m.version for m in migrations]
    if numbers != list(range(1, len(numbers) + 1)):
        raise ValueError(f"migrations: must be numbered 1, 2, … in order, got {numbers}")
    return len(numbers)


def check_version(
    migrations: Sequence[Migration[Conn]], version: int, where: str, *, allow_empty: bool = False
) -> int:
    """The latest version, after refusing a store ``version`` this code cannot read
    (newer than the latest; below 1 unless ``allow_empty``) with
    :class:`LibrarySchemaError` naming ``where`` (the file or URL)."""
    latest = check_migrations(migrations)
    if version > latest or version < (0 if allow_empty else 1):
        raise LibrarySchemaError(
            f"{where} has library schema_version {version}; this dfm2 reads schema_version "
            f"1 to {latest} (newer stores need a newer dfm2)"
        )
    return latest


def migrate(
    migrations: Sequence[Migration[Conn]],
    conn: Conn,
    current: int,
    where: str,
    record: Callable[[Migration[Conn]], None],
    target: int | None = None,
) -> list[int]:
    """Apply the steps after ``current`` up to ``target`` (default: the latest) to
    ``conn``, calling ``record(step)`` after each; returns the versions applied. The
    caller holds the transaction. A ``current`` newer than the latest raises
    :class:`LibrarySchemaError` naming ``where`` (the file or URL)."""
    latest = check_version(migrations, current, where, allow_empty=True)
    goal = latest if target is None else int(target)
    applied = []
    for step in migrations[current:goal]:
        step.apply(conn)
        record(step)
        applied.append(step.version)
    return applied
