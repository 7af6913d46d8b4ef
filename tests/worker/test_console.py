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


def test_a_local_runs_table_names_its_method_as_the_service_does():
    """The spec's name says ``learned/learned`` after a ``--set placement.relaxation=...``;
    the table gives the method label the pages and the service's tables give."""
    import io

    from rich.console import Console

    from beaconlib import parse_spec
    from worker.console import result_table, show_table

    spec = parse_spec({"preset": "smoke", "name": "learned/learned map1",
                       "placement": {"kind": "learned", "relaxation": "gumbel-softmax"}})
    buffer = io.StringIO()
    show_table(result_table(spec.name, {"metrics": {"rmse": 0.1, "num_beacons": 12.0}}, spec.method_label),
               Console(file=buffer, width=80, force_terminal=False))
    line = buffer.getvalue().splitlines()[1]
    assert "method: learned[gumbel-softmax]/learned" in line and "num_beacons: 12" in line
