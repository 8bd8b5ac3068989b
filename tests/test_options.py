"""The run-option registry: one declaration per option, everything derived from it.

Precedence is built-in default < config file < command line, decided by whether a flag was
given (never by comparing it with its default), for every kind of option.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.cli import build_parser, main
from manet_mesh.scenario import ScenarioError, load_scenario
from manet_mesh.swarm.config import load_launch_config
from manet_mesh.swarm.nodecli import config_from_args
from manet_mesh.swarm.options import (
    RunOptions,
    add_flags,
    declared,
    given,
    help_text,
    node_argv,
    resolve,
    to_json,
)
from manet_mesh.swarm.plan import plan_launch

ROOT = Path(__file__).resolve().parent.parent


def _launch_args(*flags: str) -> argparse.Namespace:
    return build_parser().parse_args(["launch", "two-walls", *flags])


def _resolved(tmp_path: Path, config: str, *flags: str) -> RunOptions:
    path = tmp_path / "c.toml"
    path.write_text("[launch]\n" + config)
    return resolve(load_launch_config(str(path)), given(_launch_args(*flags)))


# one option of each kind: (config line, its value, a flag equal to the default, default)
KINDS = {
    "bool": ("los = true\n", "los", True, ["--no-los"], False),
    "float": ("tc = 0.1\n", "tc", 0.1, ["--tc", "0"], 0.0),
    "enum": ('clock = "realtime"\n', "clock", "realtime", ["--clock", "lockstep"], "lockstep"),
    "repeatable": ('kill = ["antenna-1@5"]\n', "kill", ("antenna-1@5",),
                   ["--kill", "antenna-2@7"], None),
}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_precedence_default_then_config_then_command_line(tmp_path: Path, kind: str) -> None:
    line, name, from_config, flag, default = KINDS[kind]
    assert getattr(_resolved(tmp_path, ""), name) == getattr(RunOptions(), name)
    assert getattr(_resolved(tmp_path, line), name) == from_config
    cli = getattr(_resolved(tmp_path, line, *flag), name)
    if default is None:  # a repeatable given on the command line replaces the file's list
        assert cli == ("antenna-2@7",)
    else:  # given equal to the default, the flag still wins over the file
        assert cli == default == getattr(RunOptions(), name)


def test_the_command_line_wins_even_at_its_default_value() -> None:
    """launch two-walls --config realtime-x4 --clock lockstep runs in lockstep."""
    plan = plan_launch(load_scenario("two-walls"), load_launch_config("realtime-x4"),
                       given(_launch_args("--clock", "lockstep")))
    assert plan.options.clock == "lockstep" and plan.options.tc == 0.05
    assert any("--speed" in w for w in plan.warnings)  # 4x has no effect in lockstep


def test_node_argv_gives_a_node_the_launchers_options(tmp_path: Path) -> None:
    opts = resolve({"clock": "realtime", "speed": 3.0, "tc": 0.05, "jitter": 0.01,
                    "jitter_kind": "normal", "loss": 0.1, "los": True, "los_factor": 0.3,
                    "duration": 12.5,
                    "seed": 4, "chain": "supervisor", "kill": ("antenna-1@3", "agent@9")})
    cfg = config_from_args("antenna", ["--name", "antenna-2", "--scenario", "two-walls",
                                       "--run-id", "r", "--run-dir", str(tmp_path),
                                       *node_argv(opts)])
    node_scope = {d.name for d in declared() if "node" in d.spec.scope}
    assert {n: getattr(cfg.options, n) for n in node_scope} == {
        n: getattr(opts, n) for n in node_scope}
    assert cfg.scenario.seed == 4
    assert cfg.options.link().los_factor == 0.3  # what the node's link model gets
    assert json.loads(json.dumps(to_json(opts)))["kill"] == ["antenna-1@3", "agent@9"]


def test_help_shows_defaults_units_and_the_clocks_an_option_applies_to() -> None:
    by_name = {d.name: d for d in declared()}
    assert "[s]" in help_text(by_name["tc"]) and "(default: 0)" in help_text(by_name["tc"])
    assert "realtime only" in help_text(by_name["speed"])
    p = argparse.ArgumentParser()
    add_flags(p, "launch")
    text = p.format_help()
    for d in declared():
        assert d.flag in text, d.name
    assert "--clock {lockstep,realtime,virtual}" in text


@pytest.mark.parametrize(("flags", "needle"), [
    (["--tc", "-1"], "--tc"), (["--loss", "1.0"], "--loss"), (["--speed", "0"], "--speed"),
    (["--clock", "fast"], "--clock"), (["--progress", "loud"], "--progress"),
])
def test_a_bad_flag_value_is_refused_naming_the_flag(flags: list[str], needle: str,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    with pytest.raises(SystemExit) as exit_:
        _launch_args(*flags)
    assert exit_.value.code == 2 and needle in capsys.readouterr().err


def test_every_mistake_of_a_config_file_is_reported_at_once(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[launch]\nclok = "lockstep"\nloss = 2.0\nlos = "yes"\n')
    with pytest.raises(ScenarioError) as err:
        load_launch_config(str(path))
    text = str(err.value)
    assert "3 problems" in text and "did you mean 'clock'" in text
    assert "launch.loss" in text and "launch.los" in text


def test_adding_an_option_is_one_declaration() -> None:
    """The flags, the config keys, node argv and run.json all come from RunOptions."""
    names = [d.name for d in declared()]
    assert names == list(to_json(RunOptions()))
    assert set(names) >= {"clock", "speed", "tc", "jitter", "jitter_kind", "loss", "los",
                          "duration", "seed", "chain", "kill", "pause", "progress",
                          "los_factor"}


def _mistake_scenario(tmp_path: Path) -> Path:
    src = (ROOT / "manet_mesh" / "scenarios" / "two-walls.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(src.replace("duration = 200", "duration = 3"))
    return path


def test_sim_of_a_robot_that_does_not_reach_its_goal_exits_1_naming_the_guarantee(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = _mistake_scenario(tmp_path)
    assert "duration = 3" in scenario.read_text()
    code = main(["sim", str(scenario), "--no-plots", "--out", str(tmp_path / "run")])
    out = capsys.readouterr().out
    assert code == 1, out
    assert "guarantee failed: goals reached in order" in out


def test_check_of_a_missing_run_is_bad_input(tmp_path: Path) -> None:
    assert main(["check", str(tmp_path / "nothing")]) == 2


@pytest.mark.slow
def test_launch_config_then_flag_runs_in_lockstep(tmp_path: Path) -> None:
    """The real command: the config says real time, the flag says lockstep; run.json agrees."""
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "manet_mesh.cli", "launch", "two-walls", "--config",
         "realtime-x4", "--clock", "lockstep", "--duration", "2", "--progress", "none",
         "--no-plots", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
        timeout=600, check=False)
    assert proc.returncode in (0, 1), proc.stderr[-2000:]  # 1: the goal is not reached in 2 s
    run: dict[str, Any] = json.loads((out / "run.json").read_text())
    assert run["options"]["clock"] == "lockstep" and run["options"]["tc"] == 0.05
    assert (out / "summary.json").exists()


def test_a_round_longer_than_the_round_period_is_warned_about() -> None:
    from manet_mesh.scenario import load_scenario
    from manet_mesh.swarm.plan import plan_launch

    sc = load_scenario("two-walls")  # 7 antennas: 22 hops a round
    slow = plan_launch(sc, {"clock": "realtime", "tc": 0.25}).warnings
    assert any("22 hops = 5.50 s" in w and "2 round periods of 1 s" in w for w in slow)
    assert not any("hops" in w for w in plan_launch(sc, {"clock": "realtime", "tc": 0.05,
                                                         }).warnings)
    assert not any("hops" in w for w in plan_launch(sc, {"clock": "realtime", "tc": 0.25,
                                                         "chain": "supervisor"}).warnings)


def test_a_value_that_starts_with_a_dash_reaches_the_node(tmp_path: Path) -> None:
    """A restarted node left of the origin: `--start-pos -3.5,12.25` was taken by argparse
    for an option, and the respawned process exited with status 2 (found in CI)."""
    from manet_mesh.swarm.options import flag_value

    assert flag_value("--start-pos", "-3.5,12.25") == ["--start-pos=-3.5,12.25"]
    assert flag_value("--tc", "0.05") == ["--tc", "0.05"]
    cfg = config_from_args("antenna", ["--name", "antenna-2", "--scenario", "two-walls",
                                       "--run-id", "r", "--run-dir", str(tmp_path),
                                       "--start-number", "1",
                                       *flag_value("--start-pos", "-3.5,12.25")])
    assert cfg.start_pos == (-3.5, 12.25)
