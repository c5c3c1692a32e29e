"""``diff`` of three methods as one picture, read back with Rerun's reader: a lane of the
annotated response, one a method and one of where they differ, on one time axis over
the whole session; the class colours once; the probabilities one tab away; the
disagreements named by log file."""

from __future__ import annotations

import pytest
from conftest import write_log
from readback import parent, read_blueprint, read_rrd, views

from mhri_replay.engine.compare import compare_methods, format_report
from mhri_replay.engine.methods import resolve_methods
from mhri_replay.viz.log_rerun import DIFFER, FAILURE_COLOR, _rgba, class_colors
from mhri_replay.viz.recording import response_classes_of
from mhri_replay.viz.replayer import write_diff

METHODS = ("default", "rule:gaze", "rule:text")


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    root = tmp_path_factory.mktemp("diff3")
    made = write_log(root / "meeting_07.mcap", seconds=14, seed=11, utterance_s=1.0)
    result = compare_methods(resolve_methods(METHODS), [made.path])
    out = write_diff(result, root / "diff.rrd")
    return made, result, read_rrd(out), read_blueprint(out)


def lane(rows, path: str) -> list[tuple[float, str]]:
    """(seconds, state) of a lane, in time order; "" where a mark ends."""
    df = rows[path]
    df = df[df["StateChange:state"].notna()].sort_values("session_time", kind="stable")
    return [
        (t.total_seconds(), str(s[0]) if len(s) else "")
        for t, s in zip(df["session_time"], df["StateChange:state"], strict=True)
    ]


def test_a_lane_a_method_under_the_truth_and_over_where_they_differ(three):
    made, result, rows, _ = three
    replays, differ = result.sessions[0]
    lanes = sorted(p for p in rows if p.startswith("/decisions/"))
    assert lanes == [
        "/decisions/0_annotated",
        "/decisions/1_default",
        "/decisions/2_rule_gaze",
        "/decisions/3_rule_text",
        "/decisions/4_disagreements",
    ]
    start = replays[0].log.start_ns

    def marks(utts, state) -> list[tuple[float, str]]:
        out = []
        for u in utts:
            if (s := state(u)) is not None:
                out += [
                    ((u.utterance.start_ns - start) / 1e9, s),
                    ((u.utterance.end_ns - start) / 1e9, ""),
                ]
        return out

    def close(got, want) -> bool:
        return len(got) == len(want) and all(
            abs(a - c) < 1e-6 and b == d for (a, b), (c, d) in zip(got, want, strict=True)
        )

    assert close(
        lane(rows, "/decisions/0_annotated"),
        marks(replays[0].utterances, lambda u: u.true_response),
    )
    for path, r in zip(lanes[1:4], replays, strict=True):
        assert close(lane(rows, path), marks(r.utterances, lambda u: u.response))
    assert differ, "the three methods should disagree somewhere"
    assert close(
        lane(rows, lanes[4]),
        marks(replays[0].utterances, lambda u: DIFFER if u.utterance.id in differ else None),
    )
    # Each lane's marks in the class colours, the same in every lane; the legend once.
    colors = class_colors(response_classes_of(replays))
    for path in lanes[:4]:
        config = rows[path].dropna(subset=["StateConfiguration:values"]).iloc[0]
        assert list(config["StateConfiguration:values"]) == list(colors)
        assert list(config["StateConfiguration:colors"]) == list(_rgba(list(colors.values())))
    config = rows[lanes[4]].dropna(subset=["StateConfiguration:values"]).iloc[0]
    assert list(config["StateConfiguration:colors"]) == list(_rgba([FAILURE_COLOR]))
    legend = str(rows["/classes"]["TextDocument:text"].dropna().iloc[0][0])
    assert all(legend.count(f"**{c}**") == 1 for c in colors)


def test_the_blueprint_shows_the_whole_session_with_the_probabilities_a_tab_away(three):
    made, result, _, blueprint = three
    v = views(blueprint)
    lanes = v["Response decisions"]
    assert lanes["ViewBlueprint:class_identifier"] == ["StateTimeline"]
    assert lanes["ViewBlueprint:space_origin"] == ["decisions"]
    tabs = parent(blueprint, lanes["path"])
    assert tabs["ContainerBlueprint:container_kind"] == [1]  # tabs: lanes first, shown
    assert tabs["ContainerBlueprint:active_tab"] == tabs["ContainerBlueprint:contents"][:1]
    # The second tab: a probability plot a method.
    probabilities = blueprint["/" + tabs["ContainerBlueprint:contents"][1]]
    assert probabilities["ContainerBlueprint:display_name"] == ["Probabilities"]
    plots = [v[f"{n}: response probabilities"] for n in ("default", "rule_gaze", "rule_text")]
    assert probabilities["ContainerBlueprint:contents"] == [p["path"][1:] for p in plots]
    duration_ns = result.sessions[0][0][0].log.duration_s * 1e9
    for view in [lanes, *plots]:
        rng = blueprint[f"{view['path']}/TimeAxis"]["TimeAxis:view_range"][0]
        assert rng["start"] == 0 and abs(rng["end"] - duration_ns) < 1e3, rng
    for view in plots:  # no legend over a plot: the colours are named once, below the lanes
        assert blueprint[f"{view['path']}/PlotLegend"]["PlotLegend:visible"] == [False]
    assert v["Classes"]["ViewBlueprint:space_origin"] == ["classes"]


def test_disagreements_are_named_by_their_log_file(three):
    made, result, rows, _ = three
    report = format_report(result)
    lines = [x for x in report.splitlines() if x.startswith("  ")]
    assert lines and all(x.split()[0] == "meeting_07.mcap" for x in lines)
    assert all(u["log"] == str(made.path) for u in result.to_dict()["utterances"])
    logged = [
        str(df["TextLog:text"].dropna().iloc[0][0])
        for p, df in rows.items()
        if p.startswith("/disagreements/")
    ]
    assert logged and all("meeting_07.mcap: " in t for t in logged)
