"""sequence_drift.violations: a figure that is not a number (a diverged or empty run) misses every bound."""
import math

from fpc_ros.eval.sequence_drift import SEQUENCE_BOUNDS, violations


def test_a_nan_figure_misses_its_bound():
    figures = {name: 0.5 * bound for name, bound in SEQUENCE_BOUNDS.items()}
    assert violations(figures, SEQUENCE_BOUNDS) == []
    name = next(iter(SEQUENCE_BOUNDS))
    figures[name] = math.nan
    out = violations(figures, SEQUENCE_BOUNDS)
    assert len(out) == 1 and out[0].startswith(f"{name} nan >= ")


def test_a_figure_equal_to_its_bound_misses_it():
    assert violations({"x": 1.0}, {"x": 1.0}) == ["x 1 >= 1.0"]
