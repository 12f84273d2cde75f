"""pybullet plumbing both worlds share: silencing its C-level output, the
render-only client that holds a world's static boxes, and direct binding of a
client's hot calls."""

from __future__ import annotations

import contextlib
import functools
import inspect
import io
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Silence C-level stdout/stderr (pybullet's banners and warnings) in a block."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def render_client() -> object:
    """A pybullet client (DIRECT) with a floor plane (``client.planeId``), for a
    world's static boxes; call inside :func:`quiet_native_output` (pybullet prints its
    banner and argv to C stdout).

    The boxes live here, not in a physics client: pybullet steps every multibody at
    240 Hz even when it is fixed, massless and has no collision shape (≈ 0.3 ms per
    step for the warehouse's 387 boxes), and nothing in the physics touches them
    (crash checks are geometric). This client is never stepped; it only renders.
    """
    import pybullet as pb
    import pybullet_data
    from pybullet_utils import bullet_client

    client = bullet_client.BulletClient(connection_mode=pb.DIRECT)
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    client.planeId = client.loadURDF("plane.urdf", useFixedBase=True)
    return client


def bind_client_calls(client: object, names: tuple[str, ...]) -> None:
    """Bind pybullet functions ``names`` to ``client`` (a ``pybullet_utils``
    ``BulletClient``, e.g. PyFlyt's ``Aviary``) as instance attributes.

    ``BulletClient.__getattr__`` resolves every ``client.fn(...)`` anew: a module
    lookup, ``inspect.isbuiltin`` and a fresh ``functools.partial`` injecting the
    client id (≈ 1 µs), and PyFlyt makes ≈ 8 such calls per 240 Hz physics step. The
    attributes bound here are the very partials it would build (same function, same
    ``physicsClientId``), found by ordinary attribute lookup, so the physics is
    unchanged. Names that are constants (``LINK_FRAME``) are bound as their value;
    ``disconnect`` must not be bound (``__getattr__`` marks the client closed).
    """
    import pybullet as pb

    cid = client._client  # type: ignore[attr-defined]
    for name in names:
        if name == "disconnect":
            raise ValueError("names: 'disconnect' must stay with BulletClient.__getattr__")
        fn = getattr(pb, name)
        bound = functools.partial(fn, physicsClientId=cid) if inspect.isbuiltin(fn) else fn
        setattr(client, name, bound)
