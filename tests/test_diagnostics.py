"""The energy statistics behind `avimd compare`'s uncertainties, against many realisations of
a series whose answer is known: a linear drift plus AR(1) noise."""

import numpy as np
import pytest

from avimd.diagnostics import autocorrelation_time, energy_statistics


def _ar1(rng, phi, realisations, n):
    w = rng.normal(size=(realisations, n))
    x = np.empty_like(w)
    x[:, 0] = w[:, 0] / np.sqrt(1.0 - phi ** 2)
    for i in range(1, n):
        x[:, i] = phi * x[:, i - 1] + w[:, i]
    return x


@pytest.mark.parametrize("phi", [0.0, 0.6, 0.9])
def test_errors_match_the_spread_over_realisations(phi):
    rng = np.random.default_rng(1)
    n, slope = 1000, 0.3
    t = np.arange(n) * 0.01
    stats = [energy_statistics(t, slope * t + x) for x in _ar1(rng, phi, 300, n)]
    drift = np.array([s["drift"] for s in stats])
    std = np.array([s["std"] for s in stats])
    # the slope is unbiased, and each series' own error estimate matches the spread of the
    # estimates over the realisations (within the window's bias and the sampling noise)
    assert abs(drift.mean() - slope) < 3 * drift.std() / np.sqrt(len(drift))
    for key, spread in (("drift_error", drift.std()), ("std_error", std.std())):
        ratio = np.mean([s[key] for s in stats]) / spread
        assert 0.75 < ratio < 1.25, (key, ratio)
    # and the autocorrelation time approaches (1 + phi) / (1 - phi)
    tau = np.mean([s["tau"] for s in stats])
    assert 0.7 < tau / ((1 + phi) / (1 - phi)) < 1.15


def test_autocorrelation_time_edge_cases():
    assert autocorrelation_time(np.ones(50)) == (1.0, 1.0)
    assert autocorrelation_time([1.0, 2.0]) == (1.0, 1.0)
    s = energy_statistics([0.0, 1.0], [1.0, 2.0])
    assert s["drift_error"] == np.inf and s["std_error"] == np.inf
    # a straight line: no residual, so no uncertainty in the drift
    t = np.linspace(0, 1, 20)
    s = energy_statistics(t, 2.0 * t + 1.0)
    assert np.isclose(s["drift"], 2.0) and s["drift_error"] < 1e-12
