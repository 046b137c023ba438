"""The prediction figure (Fig. 6/7): y on the report's basis, NRMSE where the law ran.

Checked against numpy on the raw logged signals (``controller.measurement``,
``y_pred_2``, ``noise_mean``, ``fallback_code``), not against the report's own helpers.
"""

import copy
import re

import numpy as np
import pytest
from support.report_logs import run_short

from cmmvib.cosim.logreader import read_log
from cmmvib.report.runs import load_run

#: What the figure drew: per axis, its title and its lines as {label: (x, y)}.
DRAWN = []


@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prediction")
    result = run_short(folder, "  - {name: adaptive, type: adaptive}\n")
    return load_run(result.cases[0].log_path)


def _draw(record):
    """The figure of ``record`` and what it drew."""
    import cmmvib.report.figures as figures

    drawn = []
    original = figures._png

    def recording(figure):
        drawn.extend({"title": a.get_title(),
                      "lines": {line.get_label(): line.get_data() for line in a.get_lines()}}
                     for a in figure.axes)
        return original(figure)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "_png", recording)
        figure, notes = figures.prediction_figure(record, 1)
    return figure, drawn


def independent(path):
    """y, the prediction of y(k) made at k-2 on y's basis, and the NRMSE over the samples
    whose prediction was made where the law ran (fallback_code 0 at k-2) and over all,
    from the first event on; numpy on the raw logged signals."""
    log = read_log(path)
    first_event = log.metadata["cmmvib.run"]["motion_events"][0]["time_s"]
    t, measured = log.signals["controller.measurement"]
    rest_mean = measured[t < first_event - 1e-12].mean()
    y = measured - rest_mean
    raw = log.signals["controller.y_pred_2"][1] + np.nan_to_num(log.signals["controller.noise_mean"][1])
    code = log.signals["controller.fallback_code"][1]
    predicted = np.full(len(t), np.nan)
    predicted[2:] = raw[:-2] - rest_mean
    made_in_control = np.zeros(len(t), dtype=bool)
    made_in_control[2:] = code[:-2] == 0
    considered = (t >= first_event - 1e-9) & np.isfinite(predicted)

    def nrmse(mask):
        return np.sqrt(np.mean((y[mask] - predicted[mask]) ** 2)) / np.std(y[mask])

    return t, y, predicted, nrmse(considered & made_in_control), nrmse(considered), \
        int(np.sum(considered & made_in_control))


def test_nrmse_is_over_the_samples_where_the_law_used_the_prediction(adaptive):
    # The review's finding: with every sample counted, the fallbacks included (cold start,
    # quiet at rest, where y is the sensor noise and the law did not act), the tuned preset
    # showed NRMSE 1.22 on the paper's scenario, "worse than the mean", against 0.43 where
    # the law ran. The title and caption give the NRMSE where the law ran, and the other.
    _, _, _, used, everything, count = independent(adaptive.path)
    # the short run has both kinds of sample, and the two NRMSE differ in the figures shown
    assert count > 100 and used < everything and f"{used:.3g}" != f"{everything:.3g}"
    figure, drawn = _draw(adaptive)
    title = drawn[0]["title"]
    assert f"where the law ran {used:.3g}" in title, title
    assert f"over every sample from the first event {everything:.3g}" in title, title
    assert f"the {count} samples from the first event whose prediction the law used" in figure.caption
    assert re.search(rf"used \(made at a sample without a fallback\): {used:.3g};", figure.caption)


def test_prediction_quality_equals_the_independent_computation(adaptive):
    from cmmvib.report.figures import prediction_quality

    t, y, predicted, used, everything, count = independent(adaptive.path)
    quality = prediction_quality(adaptive)
    assert quality.steps == 2 and int(np.sum(quality.used)) == count
    np.testing.assert_array_equal(quality.time_s, t)
    np.testing.assert_allclose(quality.y_v, y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(quality.predicted_v, predicted, rtol=0, atol=1e-12)
    assert quality.nrmse_used == pytest.approx(used, rel=1e-12)
    assert quality.nrmse_all == pytest.approx(everything, rel=1e-12)


def test_figure_draws_y_less_the_rest_mean_and_the_prediction_on_that_basis(adaptive):
    # The figure called the raw A/D measurement, offset included, "measured y", while y
    # everywhere else in the report is the measurement less its mean over the initial rest.
    t, y, predicted, _, _, _ = independent(adaptive.path)
    _, drawn = _draw(adaptive)
    whole = drawn[0]["lines"]
    drawn_t, drawn_y = whole["measured y"]
    np.testing.assert_array_equal(drawn_t, t)
    np.testing.assert_allclose(drawn_y, y, rtol=0, atol=1e-12)
    first_event = adaptive.run_metadata["motion_events"][0]["time_s"]
    assert abs(np.mean(drawn_y[drawn_t < first_event])) < 1e-12
    assert abs(adaptive.metrics.baseline_v) > 0.01  # the offset the raw trace carried
    np.testing.assert_allclose(whole["2-step-ahead prediction"][1], predicted, rtol=0, atol=1e-12)


def test_without_fallback_codes_the_caption_says_the_nrmse_is_over_every_sample(adaptive):
    _, _, _, _, everything, _ = independent(adaptive.path)
    record = copy.copy(adaptive)
    record.log = copy.copy(adaptive.log)
    record.log.signals = {k: v for k, v in adaptive.log.signals.items() if k != "controller.fallback_code"}
    figure, drawn = _draw(record)
    assert f"over every sample from the first event {everything:.3g}" in drawn[0]["title"]
    assert "samples where the law ran are not known" in figure.caption
