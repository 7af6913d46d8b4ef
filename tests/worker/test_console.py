"""The CLI's run summary: a survey run's table has a row per method, others their metrics."""

from __future__ import annotations

from rich.console import Console

from worker.console import result_table


def rendered(table) -> str:
    console = Console(record=True, width=120)
    console.print(table)
    return console.export_text()


def test_a_survey_run_shows_each_methods_errors():
    result = {"metrics": {"knn_mean_error": 3.9}, "survey": {"methods": {
        "knn": {"mean": 3.89, "median": 3.1, "rmse": 4.4, "p75": 4.72, "p95": 8.0},
        "mlp": {"mean": 3.53, "median": 2.9, "rmse": 4.0, "p75": 4.35, "p95": 7.1}}}}
    text = rendered(result_table("tetam", result))
    assert "error on the test points" in text and "p75" in text
    assert [line.split()[1] for line in text.splitlines() if line.strip().startswith(("│ knn", "│ mlp"))] == \
        ["knn", "mlp"]
    assert "4.72" in text and "4.35" in text


def test_other_runs_show_their_metrics():
    text = rendered(result_table("learned", {"metrics": {"rmse": 0.0652, "num_beacons": 55}}))
    assert "rmse" in text and "0.0652" in text and "method" not in text
