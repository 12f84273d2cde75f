"""Breach detector: acceptance on synthetic ν, hysteresis, min duration, merging, streaming."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dfm2.monitor import (
    AdversityEvent,
    BreachDetector,
    DetectorConfig,
    TrackingErrorSignal,
    calibrate,
)

RATE_HZ = 100.0
DT_S = 1.0 / RATE_HZ


def _noise(seed: int, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """t_s (N,) at 100 Hz and ν (N,) ~ N(0.05, 0.01²)."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration_s * RATE_HZ)) * DT_S
    return t, rng.normal(0.05, 0.01, size=t.shape[0])


def _calibrated(seed: int = 1, **kwargs) -> BreachDetector:
    _, nu_cal = _noise(seed, 30.0)
    return BreachDetector(DetectorConfig(threshold=calibrate(nu_cal), **kwargs))


def _inject(t: np.ndarray, nu: np.ndarray, breaches, amplitude: float = 0.5) -> np.ndarray:
    """Add ``amplitude`` to ν on each [start_s, start_s + length_s)."""
    out = nu.copy()
    for start_s, length_s in breaches:
        out[(t >= start_s - 1e-9) & (t < start_s + length_s - 1e-9)] += amplitude
    return out


def _stream(detector: BreachDetector, t, nu, x_obs=None, x_ref=None) -> list[AdversityEvent]:
    events: list[AdversityEvent] = []
    for i in range(t.shape[0]):
        xo = None if x_obs is None else x_obs[i]
        xr = None if x_ref is None else x_ref[i]
        events += detector.update(t[i], nu[i], x_obs=xo, x_ref=xr)
    return events + detector.flush()


def _assert_same(a: list[AdversityEvent], b: list[AdversityEvent]) -> None:
    assert len(a) == len(b)
    for ea, eb in zip(a, b, strict=True):
        for key in ("onset_s", "offset_s", "peak_nu", "peak_t_s", "threshold", "truncated"):
            assert getattr(ea, key) == getattr(eb, key), key
        for key in ("t_s", "nu", "x_obs", "x_ref"):
            va, vb = getattr(ea.samples, key), getattr(eb.samples, key)
            assert (va is None) == (vb is None), key
            if va is not None:
                np.testing.assert_array_equal(va, vb)


def test_three_injected_breaches_give_three_events_at_the_right_times() -> None:
    t, nu = _noise(2, 60.0)
    truth = [(10.0, 0.6), (25.0, 1.5), (40.0, 4.0)]
    nu = _inject(t, nu, truth)
    detector = _calibrated()
    events = detector.detect(t, nu)
    assert len(events) == 3
    for event, (start_s, length_s) in zip(events, truth, strict=True):
        assert abs(event.onset_s - start_s) <= 2 * DT_S
        assert abs(event.offset_s - (start_s + length_s)) <= 2 * DT_S
        assert event.duration_s == pytest.approx(length_s, abs=4 * DT_S)
        assert event.peak_nu > 0.5 and not event.truncated
        assert np.all(event.samples.nu > detector.config.theta_off)
        assert event.samples.x_obs is None and event.samples.x_ref is None
    _assert_same(_stream(_calibrated(), t, nu), events)


def test_pure_noise_longer_than_calibration_gives_no_events() -> None:
    t, nu = _noise(3, 300.0)  # 10× the 30 s calibration run, other seed
    assert _calibrated(seed=1).detect(t, nu) == []


def test_tracking_error_noise_gives_no_events_and_a_push_gives_one() -> None:
    signal = TrackingErrorSignal()
    rng = np.random.default_rng(4)
    ref_cal = rng.uniform(-5, 5, size=(3000, 3))
    theta = calibrate(
        signal.evaluate(x_obs=ref_cal + rng.normal(0, 0.02, (3000, 3)), x_ref=ref_cal)
    )
    t = np.arange(30_000) * DT_S
    x_ref = np.c_[np.cos(0.1 * t), np.sin(0.1 * t), np.ones_like(t)]
    x_obs = x_ref + rng.normal(0, 0.02, size=x_ref.shape)
    detector = BreachDetector(DetectorConfig(threshold=theta))
    assert detector.detect(t, signal.evaluate(x_obs=x_obs, x_ref=x_ref)) == []
    x_obs[10_000:10_200, 0] += 0.5  # a 2 s gust
    events = detector.detect(t, signal.evaluate(x_obs=x_obs, x_ref=x_ref), x_obs, x_ref)
    assert len(events) == 1
    assert events[0].samples.x_obs.shape == (200, 3)
    np.testing.assert_array_equal(events[0].samples.x_ref, x_ref[10_000:10_200])


def test_chattering_near_threshold_gives_few_events() -> None:
    rng = np.random.default_rng(5)
    theta = 0.1
    t = np.arange(6000) * DT_S
    nu = theta + rng.normal(0.0, 0.05 * theta, size=t.shape[0])  # crosses θ every few samples
    events = BreachDetector(DetectorConfig(threshold=theta)).detect(t, nu)
    assert len(events) <= 2
    # Control: without hysteresis, minimum duration and merging the same input chatters.
    bare = DetectorConfig(
        threshold=theta, hysteresis_ratio=1.0, min_duration_s=0.0, merge_gap_s=0.0
    )
    assert len(BreachDetector(bare).detect(t, nu)) > 500


def test_short_spikes_are_discarded_by_min_duration() -> None:
    t, nu = _noise(6, 20.0)
    nu = _inject(t, nu, [(3.0, 0.01), (6.0, 0.2), (9.0, 0.29), (12.0, 0.31)])
    events = _calibrated().detect(t, nu)
    assert [round(e.onset_s, 2) for e in events] == [12.0]
    assert len(_calibrated(min_duration_s=0.0).detect(t, nu)) == 4


def test_merge_gap_merges_close_breaches_only() -> None:
    t, nu = _noise(7, 20.0)
    nu = _inject(t, nu, [(2.0, 1.0), (3.3, 1.0), (10.0, 1.0), (11.8, 1.0)])  # gaps 0.3 s, 0.8 s
    events = _calibrated().detect(t, nu)
    assert len(events) == 3
    merged = events[0]
    assert merged.onset_s == pytest.approx(2.0) and merged.offset_s == pytest.approx(4.3)
    assert len(merged.samples) == 230  # gap samples included
    assert len(_calibrated(merge_gap_s=0.0).detect(t, nu)) == 4
    assert len(_calibrated(merge_gap_s=2.0).detect(t, nu)) == 2


def test_event_open_at_end_is_truncated_at_last_sample() -> None:
    t, nu = _noise(8, 10.0)
    nu = _inject(t, nu, [(2.0, 1.0), (9.5, 1.0)])
    detector = _calibrated()
    events = detector.detect(t, nu)
    assert [e.truncated for e in events] == [False, True]
    assert events[1].offset_s == t[-1]
    assert events[1].samples.t_s[-1] == t[-1]
    _assert_same(_stream(_calibrated(), t, nu), events)


def test_breach_too_short_at_end_of_stream_is_discarded() -> None:
    t, nu = _noise(8, 10.0)
    nu = _inject(t, nu, [(9.5, 0.2), (9.9, 1.0)])  # 0.1 s open at the end, 0.2 s gap before
    for events in (_calibrated().detect(t, nu), _stream(_calibrated(), t, nu)):
        assert events == []
    nu = _inject(t, nu, [(9.0, 0.4)])  # a kept breach 0.1 s before the short ones
    for events in (_calibrated().detect(t, nu), _stream(_calibrated(), t, nu)):
        assert [(e.onset_s, e.truncated) for e in events] == [(pytest.approx(9.0), False)]


def test_streaming_reports_events_after_merge_gap_and_exposes_state() -> None:
    detector = _calibrated()
    t, nu = _noise(9, 6.0)
    nu = _inject(t, nu, [(1.0, 1.0)])
    closed_at = []
    for ti, vi in zip(t, nu, strict=True):
        if detector.update(ti, vi):
            closed_at.append(ti)
        if ti == pytest.approx(1.5):
            assert detector.active
            assert detector.open_event.onset_s == pytest.approx(1.0)
            assert detector.open_event.offset_s == ti
        if ti == pytest.approx(2.2):
            assert not detector.active and detector.open_event.offset_s == pytest.approx(2.0)
    assert closed_at == [pytest.approx(2.5)]  # offset 2.0 s + merge gap 0.5 s
    assert detector.open_event is None and detector.flush() == []


@pytest.mark.parametrize("seed", [11, 12, 13, 14, 15])
def test_streaming_equals_batch_on_random_breaches(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.005, 0.015, size=4000))  # irregular sampling
    nu = rng.normal(0.05, 0.01, size=t.shape[0])
    for start in rng.uniform(0, t[-1], size=25):
        nu[(t >= start) & (t < start + rng.uniform(0.05, 1.5))] += rng.uniform(0.02, 0.3)
    x_obs = rng.normal(size=(t.shape[0], 3))
    x_ref = rng.normal(size=(t.shape[0], 3))
    config = DetectorConfig(threshold=0.1)
    batch = BreachDetector(config).detect(t, nu, x_obs, x_ref)
    assert len(batch) >= 3
    _assert_same(_stream(BreachDetector(config), t, nu, x_obs, x_ref), batch)
    _assert_same(_stream(BreachDetector(config), t, nu), BreachDetector(config).detect(t, nu))


def test_timestamps_must_increase() -> None:
    detector = BreachDetector(DetectorConfig(threshold=1.0))
    with pytest.raises(ValueError, match="^t_s: must be strictly increasing"):
        detector.detect([0.0, 0.1, 0.1], [0.0, 0.0, 0.0])
    detector.update(1.0, 0.0)
    with pytest.raises(ValueError, match="^t_s: must be strictly increasing"):
        detector.update(0.5, 0.0)


@pytest.mark.parametrize(
    ("args", "bad"),
    [
        (([0.0, 0.1], [0.0, np.nan]), "nu"),
        (([0.0, np.inf], [0.0, 0.0]), "t_s"),
        (([0.0, 0.1], [0.0]), "nu"),
        (([0.0, 0.1], [0.0, 0.0], np.zeros((3, 3))), "x_obs"),
        (([0.0, 0.1], [0.0, 0.0], None, np.full((2, 3), np.nan)), "x_ref"),
    ],
)
def test_batch_bad_input_names_argument(args, bad) -> None:
    with pytest.raises(ValueError, match=f"^{bad}:"):
        BreachDetector(DetectorConfig(threshold=1.0)).detect(*args)


def test_streaming_bad_input_names_argument() -> None:
    detector = BreachDetector(DetectorConfig(threshold=1.0))
    with pytest.raises(ValueError, match="^nu:"):
        detector.update(0.0, np.nan)
    with pytest.raises(ValueError, match="^x_obs:"):
        detector.update(0.0, 0.0, x_obs=np.zeros((2, 3)))
    detector.update(0.0, 0.0, x_obs=np.zeros(3))
    with pytest.raises(ValueError, match="^x_obs: must be given for every sample"):
        detector.update(0.1, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"threshold": 0.0}, "threshold"),
        ({"threshold": np.nan}, "threshold"),
        ({"threshold": 1.0, "hysteresis_ratio": 1.2}, "hysteresis_ratio"),
        ({"threshold": 1.0, "hysteresis_ratio": 0.0}, "hysteresis_ratio"),
        ({"threshold": 1.0, "min_duration_s": -0.1}, "min_duration_s"),
        ({"threshold": 1.0, "merge_gap_s": np.inf}, "merge_gap_s"),
    ],
)
def test_bad_config_names_field(kwargs, name) -> None:
    with pytest.raises(ValueError, match=f"^{name}:"):
        DetectorConfig(**kwargs)


def test_config_from_calibration_and_dicts_are_json() -> None:
    _, nu_cal = _noise(1, 30.0)
    cal = calibrate(nu_cal)
    config = DetectorConfig(threshold=cal)
    assert config.theta_on == cal.threshold
    assert config.theta_off == pytest.approx(0.8 * cal.threshold)
    assert json.loads(json.dumps(config.to_dict()))["calibration"]["n_samples"] == 3000
    t, nu = _noise(2, 5.0)
    event = BreachDetector(config).detect(t, _inject(t, nu, [(1.0, 1.0)]))[0]
    data = json.loads(json.dumps(event.to_dict()))
    assert data["duration_s"] == pytest.approx(1.0) and len(data["samples"]["t_s"]) == 100
    assert not event.samples.nu.flags.writeable
