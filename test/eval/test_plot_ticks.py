"""The log-x error-vs-matches plot labels its x ticks when the counts span less than a decade (issue 14)."""
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from fpc_ros.eval.plots import plot_error_vs_matches  # noqa: E402


def test_error_vs_matches_has_x_tick_labels(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt
    figs = []
    monkeypatch.setattr(plt.Figure, "savefig", lambda self, *a, **k: figs.append(self))
    n = np.array([120, 180, 260, 340, 480])
    plot_error_vs_matches(tmp_path / "p.png", {"fpc_net": (n, n * 1e-3, n * 1e-4)}, "t")
    fig = figs[-1]
    fig.canvas.draw()
    for ax in fig.axes[:2]:
        lo, hi = ax.get_xlim()
        labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text() and lo <= t.get_position()[0] <= hi]
        assert len(labels) >= 2, labels
