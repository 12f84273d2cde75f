"""``dfm2 library …``: inspect, export and import a persistent danger library.

dfm2 library list   --db LIB.db
dfm2 library show   --db LIB.db ID        (a unique id prefix is enough)
dfm2 library export --db LIB.db FILE.json
dfm2 library import --db LIB.db FILE.json (creates LIB.db if absent)
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text

from dfm2._commands import command_group
from dfm2._text import literal
from dfm2.library.base import LibraryMismatchError
from dfm2.library.entry import DangerEntry
from dfm2.library.json_io import read_library_json, write_library_json
from dfm2.library.sqlite_store import SqliteLibraryStore

_SHOW_CENTERS = 10  # cause centres printed by `show` without --full


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``library`` command group to the ``dfm2`` parser."""
    actions = command_group(
        subparsers,
        "library",
        "inspect, export and import a danger library",
        "Inspect, export and import a persistent danger library (SQLite).",
    )

    def add(name: str, help_text: str) -> argparse.ArgumentParser:
        sub = actions.add_parser(name, help=help_text, description=help_text)
        sub.add_argument("--db", required=True, type=Path, help="danger library SQLite file")
        return sub

    add("list", "list the entries of a library").set_defaults(func=_cmd_list)
    show = add("show", "print one entry in full")
    show.add_argument("entry_id", metavar="ID", help="entry id or a unique prefix of it")
    show.add_argument("--full", action="store_true", help="print every value of every array")
    show.set_defaults(func=_cmd_show)
    export = add("export", "write the library to a JSON file")
    export.add_argument("file", type=Path, metavar="FILE.json")
    export.set_defaults(func=_cmd_export)
    imp = add("import", "read a JSON export into the library (created if absent)")
    imp.add_argument("file", type=Path, metavar="FILE.json")
    imp.set_defaults(func=_cmd_import)


def _console() -> Console:
    """stdout console; piped output gets a wide page instead of rich's 80 columns."""
    console = Console()
    return console if console.is_terminal else Console(width=200)


def _when(t_s: float) -> str:
    return datetime.fromtimestamp(t_s, tz=UTC).strftime("%Y-%m-%d %H:%M:%SZ")


def _num(value: float) -> str:
    return f"{value:.3g}"


def _cmd_list(args: argparse.Namespace) -> int:
    with SqliteLibraryStore.open_existing(args.db, read_only=True) as store:
        entries = store.load_all()
        title = (
            f"{args.db}: {len(entries)} entries, encoder_id={store.encoder_id}, "
            f"D={store.embedding_dim}"
        )
    table = Table(title=literal(title))
    for name, justify in (
        ("id", "left"),
        ("label / description", "left"),
        ("signal", "left"),
        ("enc.", "right"),
        ("ℓxy [m]", "right"),
        ("ℓz [m]", "right"),
        ("A", "right"),
        ("b", "right"),
        ("voxels", "right"),
        ("updated UTC", "left"),
    ):
        table.add_column(Text(name), justify=justify)  # type: ignore[arg-type]
    for e in entries:
        what = e.description if e.label is None else f"{e.label}: {e.description}"
        f = e.field
        field_cells = (
            ("-",) * 4
            if f is None
            else (
                _num(f.length_scale_xy_m),
                _num(f.length_scale_z_m),
                _num(f.intensity),
                _num(f.offset),
            )
        )
        table.add_row(
            literal(e.entry_id[:8]),
            literal(what),
            literal(e.signal_kind),
            str(e.encounter_count),
            *field_cells,
            str(e.n_voxels),
            _when(e.updated_at_s),  # type: ignore[arg-type]
        )
    _console().print(table)
    return 0


def _find(entries: list[DangerEntry], prefix: str) -> DangerEntry:
    exact = [e for e in entries if e.entry_id == prefix]
    hits = exact or [e for e in entries if e.entry_id.startswith(prefix)]
    if not hits:
        raise ValueError(f"ID: no entry id starts with {prefix!r}")
    if len(hits) > 1:
        ids = ", ".join(e.entry_id for e in hits[:5])
        raise ValueError(f"ID: prefix {prefix!r} matches {len(hits)} entries ({ids}…)")
    return hits[0]


def _cmd_show(args: argparse.Namespace) -> int:
    with SqliteLibraryStore.open_existing(args.db, read_only=True) as store:
        entry = _find(store.load_all(), args.entry_id)
    console = _console()
    rows: list[tuple[str, str]] = [
        ("entry_id", entry.entry_id),
        ("description", entry.description),
        ("label", str(entry.label)),
        ("encoder_id", entry.encoder_id),
        ("signal_kind", entry.signal_kind),
        ("encounter_count", str(entry.encounter_count)),
        ("created_at", f"{_when(entry.created_at_s)} ({entry.created_at_s!r} s)"),
        ("updated_at", f"{_when(entry.updated_at_s)} ({entry.updated_at_s!r} s)"),  # type: ignore[arg-type]
        ("metadata", json.dumps(entry.metadata, sort_keys=True)),
    ]
    emb = entry.embedding
    with np.printoptions(threshold=sys.maxsize if args.full else 12, precision=4, suppress=True):
        rows.append((f"embedding (D={entry.embedding_dim})", str(emb)))
        centers = entry.cause_centers_m
        shown = centers if args.full else centers[:_SHOW_CENTERS]
        label = f"cause_centers_m (V={entry.n_voxels})"
        text = str(shown) if centers.shape[0] else "none"
        if shown.shape[0] < centers.shape[0]:
            text += f"\n… {centers.shape[0] - shown.shape[0]} more (use --full)"
        rows.append((label, text))
    if entry.field is None:
        rows.append(("field", "not fitted"))
    else:
        rows.extend((f"field.{k}", json.dumps(v)) for k, v in entry.field.to_dict().items())
    table = Table(show_header=False, title=literal(f"danger entry {entry.entry_id}"))
    table.add_column("key", style="bold")
    table.add_column("value")
    for key, value in rows:
        table.add_row(key, literal(value))
    console.print(table)
    return 0


_SQLITE_SIDECARS = ("-wal", "-shm", "-journal")  # files SQLite keeps beside a database


def _is_library_file(path: Path, db: Path) -> bool:
    """Whether ``path`` names the library ``db`` or one of its SQLite sidecar files,
    existing or not: the same path once links and relative parts are resolved (SQLite
    keeps the sidecars beside the resolved file), or the same file by a hard link."""
    real = db.resolve()
    names = [real, *(real.with_name(real.name + s) for s in _SQLITE_SIDECARS)]
    target = path.resolve()
    for name in names:
        if target == name:
            return True
        try:
            if name.exists() and path.exists() and path.samefile(name):
                return True
        except OSError:
            continue
    return False


def _refuse_the_library(file: Path, db: Path, verb: str) -> None:
    if _is_library_file(file, db):
        raise ValueError(
            f"FILE.json: {file} is the library itself ({db}); {verb} would "
            "overwrite it — name another file"
        )


def _cmd_export(args: argparse.Namespace) -> int:
    _refuse_the_library(Path(args.file), Path(args.db), "exporting there")
    with SqliteLibraryStore.open_existing(args.db, read_only=True) as store:
        entries = store.load_all()
        path = write_library_json(args.file, store.encoder_id, store.embedding_dim, entries)
    _console().print(literal(f"exported {len(entries)} entries from {args.db} to {path}"))
    return 0


def _cmd_import(args: argparse.Namespace) -> int:
    _refuse_the_library(Path(args.file), Path(args.db), "importing it into itself")
    dump = read_library_json(args.file)
    try:
        store = SqliteLibraryStore(args.db, dump.encoder_id, dump.embedding_dim)
    except LibraryMismatchError as exc:
        raise LibraryMismatchError(f"{args.file} does not fit {args.db}: {exc}") from None
    with store:
        existing = {e.entry_id for e in store.load_all()}
        store.upsert(dump.entries)
    replaced = sum(e.entry_id in existing for e in dump.entries)
    _console().print(
        literal(
            f"imported {len(dump.entries)} entries from {args.file} into {args.db} "
            f"({len(dump.entries) - replaced} new, {replaced} replaced)"
        )
    )
    return 0
