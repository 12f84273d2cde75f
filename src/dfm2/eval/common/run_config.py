"""The config file every run folder holds (``config.json``): the command's own
settings and the fully resolved config of every agent it ran. ``--config FILE`` on the
same command runs it again with exactly those settings and agents (options given on
the command line win over the file's settings)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from dfm2._files import write_text_atomic
from dfm2._parse import loads_json

C = TypeVar("C")

FORMAT = "dfm2-run-config"
VERSION = 1


@dataclass(frozen=True)
class RunConfig:
    """command: what ran (``"demo"``, ``"bench warehouse"``, ``"bench corridor"``);
    settings: the command's settings as plain JSON values; agents: method name → that
    agent's resolved config (its ``to_dict()``)."""

    command: str
    settings: dict[str, Any]
    agents: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # plain JSON values (tuples become lists), so a written and a read config compare
        try:
            plain = json.loads(json.dumps({"settings": self.settings, "agents": self.agents}))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"run config: settings and agents must be JSON data ({exc})") from None
        object.__setattr__(self, "settings", plain["settings"])
        object.__setattr__(self, "agents", plain["agents"])

    def write(self, directory: Path) -> Path:
        """Write ``directory/config.json``; returns its path."""
        doc = {"format": FORMAT, "version": VERSION, "command": self.command}
        doc.update(settings=self.settings, agents=self.agents)
        path = Path(directory) / "config.json"
        write_text_atomic(path, json.dumps(doc, indent=2))
        return path

    @classmethod
    def read(cls, path: str | Path, command: str | None = None) -> RunConfig:
        """Read a run folder's config file (or the folder itself) written by
        ``command`` (None: by any command); every problem names the file."""
        p = Path(path)
        p = p / "config.json" if p.is_dir() else p
        try:
            doc = loads_json(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"--config: {p}: cannot read ({exc.strerror or exc})") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"--config: {p}: not valid JSON ({exc})") from None
        if not isinstance(doc, Mapping) or doc.get("format") != FORMAT:
            raise ValueError(f"--config: {p}: not a dfm2 run config (no format {FORMAT!r})")
        if doc.get("version") != VERSION:
            raise ValueError(
                f"--config: {p}: version {doc.get('version')!r}, this dfm2 reads {VERSION}"
            )
        if command is not None and doc.get("command") != command:
            raise ValueError(
                f"--config: {p} was written by {doc.get('command')!r}, not {command!r}"
            )
        settings, agents = doc.get("settings"), doc.get("agents", {})
        if not isinstance(settings, Mapping) or not isinstance(agents, Mapping):
            raise ValueError(f"--config: {p}: 'settings' and 'agents' must be objects")
        bad = [m for m, a in agents.items() if not isinstance(a, Mapping)]
        if bad:
            raise ValueError(f"--config: {p}: agents {bad} are not objects")
        agents = {m: dict(a) for m, a in agents.items()}
        return cls(str(doc.get("command")), dict(settings), agents)


def suite_run_config(
    command: str, config: Any, agent_config: Callable[[Any, str], Any]
) -> RunConfig:
    """A suite's run config: its config dataclass's settings (all but ``agents``) and
    ``agent_config(config, method).to_dict()`` for each of its methods."""
    settings = {k: v for k, v in dataclasses.asdict(config).items() if k != "agents"}
    agents = {m: agent_config(config, m).to_dict() for m in config.methods}
    return RunConfig(command, settings, agents)


def suite_config(cls: type[C], saved: RunConfig, **settings: Any) -> C:
    """The suite config ``cls`` of a saved run, ``settings`` replacing its own and its
    agents built from the file's."""
    merged = {**saved.settings, **settings}
    merged = {k: tuple(v) if isinstance(v, list) else v for k, v in merged.items()}
    try:
        return cls(**merged, agents=saved.agents)
    except TypeError as exc:
        raise ValueError(f"--config: the bench settings do not fit this dfm2 ({exc})") from None
