"""The plots say what they draw: `hexlink report`'s altitude plot is "vs reference" only with a reference drawn,
and no plot asks matplotlib for a legend with nothing in it (its "No artists with labels found to put in legend"
warning, made an error here) — a campaign panel with no paired flights, a scenario nobody flew."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from hexlink.campaign.report import write_plots as campaign_plots
from hexlink.campaign.spec import from_dict
from hexlink.experiments import vs_ardupilot
from hexlink.flight import plots
from hexlink.link.logs import STATE_COLUMNS
from hexlink.sitl import report


@pytest.fixture
def strict():
    """matplotlib (Agg) with every warning an error, for the length of a test."""
    plots.pyplot()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.fixture
def figures(monkeypatch):
    """The title and the axes of each figure the report saves, as it saves it."""
    seen: list[tuple] = []
    save = report.save_figure

    def keep(fig, path, title):
        ax = fig.axes[0]
        seen.append((title, [line.get_label() for line in ax.get_lines()], ax.get_legend()))
        return save(fig, path, title)

    monkeypatch.setattr(report, "save_figure", keep)
    return seen


def _flight_dir(tmp_path, reference: str | None):
    d = tmp_path / "flight"
    d.mkdir()
    t = np.arange(0, 4, 0.01)
    states = np.zeros((len(t), len(STATE_COLUMNS)))
    states[:, 0], states[:, 3] = t, np.minimum(5.0, 2.0 * t)
    states.astype("<f8").tofile(d / "sim_states.f64")
    (d / "flight.json").write_text(json.dumps({"clock": "lockstep", "controller": "smc", "reference": reference}))
    return d


def test_an_altitude_without_a_reference_is_titled_altitude_only(tmp_path, strict, figures):
    d = _flight_dir(tmp_path, None)
    paths = report.write_plots(report.build_report(d), d / "report")
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["report_altitude.png"]
    (title, lines, legend), = figures
    assert title == "Altitude (no reference flown)"
    assert lines == ["altitude"] and legend is None


def test_an_altitude_with_a_reference_draws_it_and_says_so(tmp_path, strict, figures):
    d = _flight_dir(tmp_path, "z=5")
    report.write_plots(report.build_report(d), d / "report")
    (title, lines, legend), = figures
    assert title == "Altitude vs reference"
    assert lines == ["altitude", "reference (z=5)"] and [t.get_text() for t in legend.get_texts()] == lines


def test_a_campaign_whose_rows_have_no_pairs_to_compare_plots_without_a_warning(tmp_path, strict):
    """The link-sweep campaign's mission flights have no iae_z / iae_roll: the default SMC-vs-others panels are
    empty (and that plot is not written)."""
    spec = from_dict({"name": "sweep", "engine": "inprocess", "base": {"mission": "takeoff-hold-land", "seed": 0},
                      "grid": {"controller": ["smc", "pid"], "loss": [0.0, 0.1]}})
    rows = [{"controller": c, "loss": loss, "mission": "takeoff-hold-land", "seed": 0, "hold_iae": 0.1 + loss}
            for c in ("smc", "pid") for loss in (0.0, 0.1)]
    written = campaign_plots(rows, spec, tmp_path)
    assert [p.name for p in written] == ["distributions.png"]


def test_a_campaign_compare_panel_without_pairs_beside_one_with_pairs_plots_without_a_warning(tmp_path, strict):
    spec = from_dict({"name": "mass", "engine": "inprocess", "base": {"duration_s": 1.0},
                      "grid": {"controller": ["smc", "pid"], "mass_kg": [1.83, 2.5]},
                      "report": {"compare": ["iae_z", "iae_roll"]}})
    rows = [{"controller": c, "mass_kg": m, "duration_s": 1.0, "iae_z": m + (c == "pid"), "iae_roll": None}
            for c in ("smc", "pid") for m in (1.83, 2.5)]                   # iae_roll: nothing to pair
    assert "smc_vs_others.png" in [p.name for p in campaign_plots(rows, spec, tmp_path)]


def test_the_vs_ardupilot_plot_of_a_scenario_nobody_flew_has_no_empty_legend(tmp_path, strict):
    paths = vs_ardupilot.plot({"scenarios": {"step": {}}}, tmp_path, ["arducopter", "smc"])
    assert paths == [str(tmp_path / "vs_ardupilot.png")]


def test_the_legend_helper_draws_one_only_for_labelled_artists(strict):
    fig, (a, b) = plots.pyplot().subplots(1, 2)
    a.plot([0, 1], [0, 1], label="smc")
    b.plot([0, 1], [1, 0])
    plots.legend(a, fontsize=7)
    plots.legend(b)
    assert a.get_legend() is not None and b.get_legend() is None
    plots.pyplot().close(fig)
