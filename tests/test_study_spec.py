"""Study files are refused before anything runs, naming the file and every bad field; a good
one expands into runs whose ids, commands and options are what the file says."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from manet_mesh.study.grid import command, expand, option_flags, value_label
from manet_mesh.study.load import load_study
from manet_mesh.study.spec import StudyError
from manet_mesh.swarm.options import add_flags, given


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def problems(path: Path) -> dict[str, str]:
    with pytest.raises(StudyError) as info:
        load_study(path)
    assert str(path) in str(info.value)
    return dict(info.value.problems)


def test_a_good_study_expands_into_the_cross_product_times_the_seeds(tmp_path: Path) -> None:
    p = write(tmp_path, """
scenario = "two-walls"
seeds = { first = 3, count = 2 }
[fixed]
clock = "lockstep"
duration = 30.0
[grid]
tc = [0.0, 0.1, 0.05]
chain = ["election", "supervisor"]
""")
    st = load_study(p)
    assert st.mode == "launch" and st.seeds == (3, 4) and st.name == "s"
    runs = expand(st)
    assert len(runs) == 3 * 2 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert runs[0].run_id == "tc-0_chain-election_seed-3"
    assert [r.seed for r in runs[:4]] == [3, 4, 3, 4]  # seeds innermost, first axis slowest
    assert [dict(r.cell)["tc"] for r in runs[::4]] == [0.0, 0.1, 0.05]
    assert all(r.option_map["duration"] == 30.0 and r.option_map["clock"] == "lockstep"
               for r in runs)


def test_the_command_gives_the_run_exactly_its_options(tmp_path: Path) -> None:
    p = write(tmp_path, """
scenario = "two-walls"
seeds = [7]
[fixed]
clock = "realtime"
los = true
speed = 4.0
[grid]
kill = [[], ["antenna-4@30", "antenna-2@40"]]
pause = ["antenna-3@10+5"]
""")
    runs = expand(load_study(p))
    assert [r.run_id for r in runs] == [
        "kill-none_pause-antenna-3@10+5_seed-7",
        "kill-antenna-4@30,antenna-2@40_pause-antenna-3@10+5_seed-7"]
    parser = argparse.ArgumentParser()
    add_flags(parser, "launch")
    for r in runs:
        argv = command(r, "OUT")
        assert argv[3:5] == ["launch", "two-walls"] and argv[argv.index("--seed") + 1] == "7"
        back = given(parser.parse_args(option_flags(r.option_map)))
        assert back == {k: v for k, v in r.option_map.items() if v != ()}  # () = no flag
    assert runs[1].option_map["kill"] == ("antenna-4@30", "antenna-2@40")
    assert runs[0].option_map["pause"] == ("antenna-3@10+5",)  # a string: one fault


def test_every_problem_of_a_file_is_named_at_once(tmp_path: Path) -> None:
    p = write(tmp_path, """
scenario = "two-walls"
mode = "swarm"
seeds = [1, 1]
colour = "red"
[fixed]
clok = "lockstep"
seed = 4
[grid]
tc = [0.0, -0.1]
loss = []
""")
    got = problems(p)
    assert "did you mean 'clock'" in got["fixed.clok"]
    assert "seeds" in got["fixed.seed"]
    assert ">= 0" in got["grid.tc[1]"]
    assert "non-empty list" in got["grid.loss"]
    assert "launch, sim" in got["mode"]
    assert "twice" in got["seeds"]
    assert "unknown key" in got["colour"]


@pytest.mark.parametrize(("text", "field", "words"), [
    ('seeds = [1]\n', "scenario", "built-in"),
    ('scenario = "nowhere.toml"\nseeds = [1]\n', "scenario", "no built-in scenario or file"),
    ('scenario = "two-walls"\n', "seeds", "missing"),
    ('scenario = "two-walls"\nseeds = { first = 1, count = 0 }\n', "seeds.count", ">= 1"),
    ('scenario = "two-walls"\nseeds = [1]\ntimeout_s = 0\n', "timeout_s", "> 0"),
    ('scenario = "two-walls"\nseeds = [1]\n[fixed]\ntc = 0.1\n[grid]\ntc = [0.2]\n',
     "grid.tc", "not both"),
    ('scenario = "two-walls"\nseeds = [1]\n[grid]\ntc = 0.1\n', "grid.tc", "[fixed]"),
    ('scenario = "two-walls"\nseeds = [1]\n[grid]\ntc = [0.1, 0.1]\n', "grid.tc", "twice"),
    ('scenario = "two-walls"\nseeds = [1]\n[fixed]\nclock = "sundial"\n', "fixed.clock",
     "lockstep, realtime, virtual"),
])
def test_one_bad_field(tmp_path: Path, text: str, field: str, words: str) -> None:
    assert words in problems(write(tmp_path, text))[field]


def test_runs_their_command_would_refuse_are_refused_before_any_runs(tmp_path: Path) -> None:
    p = write(tmp_path, """
scenario = "two-walls"
seeds = [1, 2]
[fixed]
clock = "lockstep"
[grid]
loss = [0.0, 0.1]
kill = [[], ["antenna-99@10"]]
""")
    got = problems(p)
    text = " ".join(f"{k}: {v}" for k, v in got.items())
    assert "antenna-99" in text  # the unknown node, named
    assert "loss=0.1" in text and "--loss 0" in text  # lockstep election on a lossy radio


def test_sim_mode_needs_the_virtual_clock_for_radio_options(tmp_path: Path) -> None:
    p = write(tmp_path, 'scenario = "two-walls"\nmode = "sim"\nseeds = [1]\n'
                        '[grid]\ntc = [0.0, 0.1]\n')
    assert "clock = \"virtual\"" in " ".join(problems(p).values())
    p = write(tmp_path, 'scenario = "two-walls"\nmode = "sim"\nseeds = [1]\n'
                        '[fixed]\nclock = "lockstep"\n', "t.toml")
    assert "virtual clock only" in " ".join(problems(p).values())
    ok = write(tmp_path, 'scenario = "two-walls"\nmode = "sim"\nseeds = [1, 2]\n', "u.toml")
    runs = expand(load_study(ok))  # the centralized sim: only the seed
    assert command(runs[0], "O")[3:5] == ["sim", "two-walls"]


def test_a_scenario_path_is_found_beside_the_study_file(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[1] / "manet_mesh" / "scenarios" / "two-walls.toml"
    (tmp_path / "mine.toml").write_text(src.read_text())
    st = load_study(write(tmp_path, 'scenario = "mine.toml"\nseeds = [1]\n'))
    assert st.scenario == str((tmp_path / "mine.toml").resolve())


def test_value_labels_are_short_and_distinct() -> None:
    assert [value_label(v) for v in (0.1, 1.0, 0.30000000000000004, True, (), ("a", "b"))] \
        == ["0.1", "1", "0.30000000000000004", "on", "none", "a,b"]


def test_dry_run_prints_every_run_and_its_command_and_creates_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from manet_mesh.cli import main

    p = write(tmp_path, 'scenario = "two-walls"\nseeds = [1, 2]\n[fixed]\nclock = "realtime"\n'
                        '[grid]\ntc = [0.0, 0.05]\n')
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5 and lines[-1].startswith("4 runs (0 deterministic, 4 real time)")
    assert lines[1].startswith("tc-0_seed-2: ") and "launch two-walls" in lines[1]
    assert "--tc 0.05" in lines[2] and "--clock realtime" in lines[2]
    assert not out.exists()


@pytest.mark.slow  # a subprocess
def test_a_dry_run_piped_into_head_ends_without_a_traceback(tmp_path: Path) -> None:
    import subprocess
    import sys

    # 350 runs print about 80 KB, more than a pipe holds: `head` leaves while it is written
    p = write(tmp_path, 'scenario = "two-walls"\nseeds = { first = 1, count = 350 }\n'
                        '[fixed]\nclock = "lockstep"\n')
    cmd = f"{sys.executable} -m manet_mesh.cli study {p} --dry-run | head -1"
    proc = subprocess.run(["bash", "-c", f"set -o pipefail; {cmd}"], capture_output=True,
                          text=True, timeout=60, cwd=tmp_path)
    assert proc.stdout.startswith("seed-1: ")
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_a_bad_study_file_exits_2_naming_the_field_and_runs_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from manet_mesh.cli import main

    p = write(tmp_path, 'scenario = "two-walls"\nseeds = [1]\n[grid]\nlos_factr = [0.5]\n')
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "grid.los_factr" in err and "los_factor" in err
    assert not out.exists()


def test_a_directory_holding_a_study_is_not_overwritten(tmp_path: Path) -> None:
    from manet_mesh.study.runner import StudyRunError, run_study

    p = write(tmp_path, 'scenario = "two-walls"\nmode = "sim"\nseeds = [1]\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "study.json").write_text(json.dumps({"study": {"scenario": "building"}}))
    with pytest.raises(StudyRunError, match="--resume"):
        run_study(load_study(p), out, progress=False)
    with pytest.raises(StudyRunError, match="another scenario"):
        run_study(load_study(p), out, resume=True, progress=False)


def test_a_fault_schedule_file_is_found_beside_the_study(tmp_path: Path) -> None:
    (tmp_path / "f.toml").write_text('[[faults]]\nkind = "kill"\nnode = "antenna-4"\nat = 30.0\n')
    st = load_study(write(tmp_path, 'scenario = "two-walls"\nseeds = [1]\n[fixed]\n'
                                    'clock = "realtime"\n[grid]\nfaults = ["f.toml"]\n'))
    assert st.grid["faults"] == (str((tmp_path / "f.toml").resolve()),)


def test_run_ids_stay_put_when_the_grid_grows(tmp_path: Path) -> None:
    small = write(tmp_path, 'scenario = "two-walls"\nseeds = [1]\n[fixed]\nclock = "realtime"\n'
                            '[grid]\npartition = ["base|*@10+5"]\n', "a.toml")
    big = write(tmp_path, 'scenario = "two-walls"\nseeds = [1, 2]\n[fixed]\nclock = "realtime"\n'
                          '[grid]\npartition = ["base|*@10+5", "base,agent|*@10+5"]\n', "b.toml")
    a, b = expand(load_study(small)), expand(load_study(big))
    assert a[0].run_id == b[0].run_id  # '|' and '*' are spelled with a hash of the values
    assert "|" not in a[0].run_id and "*" not in a[0].run_id
    assert len({r.run_id for r in b}) == 4


def test_no_option_is_also_an_outcome_column() -> None:
    from manet_mesh.study.tables import OUTCOME_COLUMNS
    from manet_mesh.swarm.options import declared

    assert not {d.name for d in declared()} & set(OUTCOME_COLUMNS)


def test_resume_needs_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from manet_mesh.cli import main

    p = write(tmp_path, 'scenario = "two-walls"\nmode = "sim"\nseeds = [1]\n')
    assert main(["study", str(p), "--resume"]) == 2
    assert "--resume needs --out" in capsys.readouterr().err


def test_a_run_is_another_run_when_its_scenario_file_changed(tmp_path: Path) -> None:
    from manet_mesh.study.execute import run_spec

    src = Path(__file__).resolve().parents[1] / "manet_mesh" / "scenarios" / "two-walls.toml"
    (tmp_path / "mine.toml").write_text(src.read_text())
    run = expand(load_study(write(tmp_path, 'scenario = "mine.toml"\nseeds = [1]\n')))[0]
    before = run_spec(run)
    (tmp_path / "mine.toml").write_text(src.read_text().replace("duration = 200.0",
                                                                "duration = 150.0"))
    assert run_spec(run) != before and run_spec(run)["options"] == before["options"]


def test_a_list_of_scenarios_is_the_slowest_axis_and_never_a_run_option(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[1] / "manet_mesh" / "scenarios" / "two-walls.toml"
    (tmp_path / "mine.toml").write_text(src.read_text())
    st = load_study(write(tmp_path, 'scenario = ["u-turn", "mine.toml"]\nseeds = [1, 2]\n'
                                    '[fixed]\nclock = "lockstep"\n[grid]\ntc = [0.0, 0.1]\n'))
    assert st.scenarios == ("u-turn", str((tmp_path / "mine.toml").resolve()))
    assert list(st.axes) == ["scenario", "tc"] and st.axes["scenario"] == ("u-turn", "mine")
    runs = expand(st)
    assert [r.run_id for r in runs[:3]] == ["scenario-u-turn_tc-0_seed-1",
                                            "scenario-u-turn_tc-0_seed-2",
                                            "scenario-u-turn_tc-0.1_seed-1"]
    assert runs[-1].scenario == st.scenarios[1] and dict(runs[-1].cell)["scenario"] == "mine"
    assert all("scenario" not in r.option_map for r in runs)
    assert command(runs[-1], "O")[3:5] == ["launch", st.scenarios[1]]
    assert "--scenario" not in command(runs[-1], "O")
    assert st.to_json()["scenario"] == list(st.scenarios)


def test_every_bad_scenario_of_a_list_is_named_by_its_index(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[1] / "manet_mesh" / "scenarios" / "two-walls.toml"
    (tmp_path / "two-walls.toml").write_text(src.read_text())
    got = problems(write(tmp_path, 'scenario = ["u-turn", "nowhere", 3, "two-walls",\n'
                                   '            "two-walls.toml"]\nseeds = [1]\n'))
    assert "no built-in scenario or file 'nowhere'" in got["scenario[1]"]
    assert "got 3" in got["scenario[2]"]
    assert "named 'two-walls'" in got["scenario[4]"]  # its stem is the built-in's name
    assert "non-empty" in problems(write(tmp_path, "scenario = []\nseeds = [1]\n", "e.toml"))[
        "scenario"]
