"""sdp.serving.latency (``sdp serve --bench``): every row measured, the guided rows included."""

from serve_fixtures import small_sdp

from sdp.serving.latency import format_latency, measure_latency


def test_measure_latency_reports_every_path():
    result = measure_latency(small_sdp(), requests=2, warmup=1)
    assert list(result) == ["local predict_action", "local predict_action, guide=guided",
                            "local predict_action, guide=replace", "server inference", "round trip (predict)",
                            "round trip (ping)"]
    for name, row in result.items():
        assert 0 < row["median_ms"] <= row["p90_ms"] + 1e-9, (name, row)
    assert result["round trip (ping)"]["median_ms"] < result["round trip (predict)"]["median_ms"]
    table = format_latency(result)
    assert "guide=guided" in table and len(table.splitlines()) == 2 + len(result)
