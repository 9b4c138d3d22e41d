"""The figures say why a panel is empty, label a rejected fit as rejected, keep legends
readable, and count iterations in whole numbers (issue 33, figures)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")


def _rows(ks_fit=None, shape="neither"):
    return [dict(layout="e = 8 mm, s = 40 mm", slope=s, manning_n=n, ks_fit=ks_fit,
                 hydraulic_radius=0.1, unit_discharge=q, steady=True, profile_shape=shape)
            for s, n, q in ((0.01, 0.03, 0.065), (0.02, 0.044, 0.066))]


def _figures(monkeypatch):
    """The figures the plot functions save, kept open (their axes read back)."""
    from sphks import plots

    kept = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, pdf: kept.append(fig) or [path])
    return plots, kept


def _texts(ax) -> str:
    return " ".join(t.get_text() for t in ax.texts)


def test_sweep_figures_without_a_log_law_member_say_why(monkeypatch, tmp_path):
    plots, kept = _figures(monkeypatch)
    plots.plot_ks_against_n(_rows(), str(tmp_path / "f9.png"))
    plots.plot_against_discharge(_rows(), str(tmp_path / "f10.png"))
    fig9, fig10 = kept
    (ax9,) = fig9.axes
    assert "no member has a log-law profile" in _texts(ax9)
    assert "reference curves only" in _texts(ax9) and "neither" in _texts(ax9)
    assert all(t.get_fontsize() >= 8 for t in ax9.get_legend().get_texts())
    left, right = fig10.axes
    assert "no member has a log-law profile" in _texts(left)
    assert left.get_yscale() == "linear" and list(left.get_yticks()) == []
    assert _texts(right) == ""   # the n panel has its points
    assert all(t.get_fontsize() >= 8 for t in right.get_legend().get_texts())


def test_sweep_figures_with_a_fitted_ks_draw_it_without_a_note(monkeypatch, tmp_path):
    plots, kept = _figures(monkeypatch)
    plots.plot_ks_against_n(_rows(0.002, "log-law"), str(tmp_path / "f9.png"))
    plots.plot_against_discharge(_rows(0.002, "log-law"), str(tmp_path / "f10.png"))
    assert _texts(kept[0].axes[0]) == "" and _texts(kept[1].axes[0]) == ""
    assert kept[1].axes[0].get_yscale() == "log"


def test_atlas_figures_count_the_members_verdicts_and_say_what_hollow_is(monkeypatch,
                                                                         tmp_path):
    """An atlas point stands for several members ("2 neither"): the note sums them, and
    the titles say that hollow is "not one flow" there (a sweep's: "not steady")."""
    from sphks.atlas.charts import plot_discharge, plot_ks

    plots, kept = _figures(monkeypatch)
    points = [dict(elevation=0.008, spacing=0.04, slope=s, manning_n=n, ks_fit=math.nan,
                   hydraulic_radius=0.1, unit_discharge=q, flow_state=state,
                   profile_shapes=shapes)
              for s, n, q, state, shapes in ((0.01, 0.03, 0.065, "one flow", "2 neither"),
                                             (0.02, 0.044, 0.066, "two flows",
                                              "1 neither, 1 parabolic"))]
    plot_ks(points, str(tmp_path / "ks.png"))
    plot_discharge(points, str(tmp_path / "q.png"))
    (ax9,), (left, right) = kept[0].axes, kept[1].axes
    for ax in (ax9, left):
        assert "the members' profiles: 3 neither, 1 parabolic)" in _texts(ax), _texts(ax)
    assert all("hollow: not one flow" in ax.get_title() for ax in (ax9, left, right))
    plots.plot_ks_against_n(_rows(), str(tmp_path / "f9.png"))
    assert "hollow: not steady" in kept[2].axes[0].get_title()
    assert "the members' profiles: 2 neither)" in _texts(kept[2].axes[0])


def _profile_result(accepted: bool):
    profile = SimpleNamespace(velocity=np.array([0.3, 0.8, 1.0]),
                              z=np.array([0.02, 0.06, 0.12]), spread=np.full(3, 0.05))
    fit = SimpleNamespace(displacement=0.0, ks=0.07001, friction_velocity=0.1, r_squared=0.5)
    parabola = SimpleNamespace(coefficients=(0.2, 10.0, -40.0), r_squared=0.95)
    return dict(profile=profile, loglaw=fit, parabola=parabola, depth=0.14, manning_n=0.03,
                bulk_velocity=0.9, ks_fit=0.07001 if accepted else None,
                profile_shape="log-law" if accepted else "parabolic")


def test_a_rejected_log_law_fit_is_not_labelled_as_a_result(monkeypatch, tmp_path):
    plots, kept = _figures(monkeypatch)
    plots.plot_profile(_profile_result(False), str(tmp_path / "p.png"))
    labels = [t.get_text() for t in kept[0].axes[0].get_legend().get_texts()]
    assert not any("ks = 70.01 mm" in label for label in labels), labels
    assert any(label.startswith("log-law fit, rejected (verdict: parabolic)") for label in labels)
    assert not any("pseudo-bottom" in label for label in labels)
    plots.plot_profile(_profile_result(True), str(tmp_path / "q.png"))
    labels = [t.get_text() for t in kept[1].axes[0].get_legend().get_texts()]
    assert any("log law: ks = 70.01 mm" in label for label in labels), labels


def test_convergence_plot_counts_whole_iterations(tmp_path):
    from matplotlib.ticker import MaxNLocator

    from sphks.calibration.records import Confirmation, Iterate, Result
    from sphks.calibration.report import convergence_figure, plot_convergence
    from sphks.cli import QUICK_CONFIG
    from sphks.config import calibration_settings, load
    from sphks.geometry.roughness import RoughnessLayout

    settings = calibration_settings(load(QUICK_CONFIG)[0])
    one = Iterate(iteration=0, elevation=0.008, spacing=0.04, manning_n=0.05,
                  relative_error=0.4, n_error=math.nan, uniform_n=math.nan,
                  bulk_velocity=0.6, depth=0.1, energy_slope=0.01, steady=True,
                  runaway=False, dn_de=-1.7, dn_ds=0.1, gradient_source="finite_difference",
                  wall_seconds=30.0, simulated=0.2)
    for history in ([one], [one, one._replace(iteration=1), one._replace(iteration=2)]):
        result = Result(settings, history, RoughnessLayout(0.008, 0.04), 0.05, False,
                        "not converged", confirmation=Confirmation(manning_n=0.047,
                                                                   half_width=0.001))
        fig = convergence_figure(result)
        for ax in fig.axes:
            assert isinstance(ax.xaxis.get_major_locator(), MaxNLocator)
            ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
            assert ticks and all(float(t).is_integer() for t in ticks), ticks
        assert fig.axes[1].get_xlim()[0] <= -0.5 and fig.axes[1].get_xlim()[1] >= len(history) - 0.5
    plot_convergence(result, str(tmp_path / "c.png"))
    assert (tmp_path / "c.png").stat().st_size > 1000
