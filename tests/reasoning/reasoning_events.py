"""Synthetic adversity events for the reasoning tests."""

from __future__ import annotations

import numpy as np

from dfm2.monitor.events import make_event


def pushed_event(push_dir=(0.0, 1.0), speed_mps: float = 1.5, push_m: float = 0.6):
    """Flying east at ``speed_mps``; pushed ``push_m`` along ``push_dir`` over 2 s."""
    t = np.linspace(10.0, 12.0, 41)
    x_ref = np.stack([speed_mps * (t - 10.0) + 5.0, np.full_like(t, 5.0), np.full_like(t, 1.5)], 1)
    bump = push_m * np.sin(np.pi * (t - 10.0) / 2.0)
    x_obs = x_ref.copy()
    x_obs[:, :2] += bump[:, None] * np.asarray(push_dir)[None, :]
    nu = np.linalg.norm(x_obs - x_ref, axis=1) + 0.05
    return make_event(
        t, nu, x_obs, x_ref, onset_s=10.0, offset_s=12.0, threshold=0.15, truncated=False
    )


def covariance_event():
    t = np.linspace(3.0, 6.0, 31)
    nu = 0.5 + 2.0 * np.sin(np.pi * (t - 3.0) / 3.0)
    return make_event(t, nu, None, None, onset_s=3.0, offset_s=6.0, threshold=0.8, truncated=False)
