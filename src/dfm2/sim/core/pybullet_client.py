"""pybullet plumbing both worlds share: silencing its C-level output and the
render-only client that holds a world's static boxes."""

from __future__ import annotations

import contextlib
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
