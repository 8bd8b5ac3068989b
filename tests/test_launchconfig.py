"""deploy/*.toml launch configs: the shipped ones load, bad ones are refused by name."""

from __future__ import annotations

from pathlib import Path

import pytest

from manet_mesh.cli import main
from manet_mesh.scenario import ScenarioError
from manet_mesh.swarm.config import DEPLOY_DIR, load_launch_config


@pytest.mark.parametrize("name", sorted(p.stem for p in DEPLOY_DIR.glob("*.toml")))
def test_shipped_configs_load(name: str) -> None:
    cfg = load_launch_config(name)
    assert cfg["clock"] in ("lockstep", "realtime", "virtual")


@pytest.mark.parametrize(("text", "field"), [
    ('[launch]\nclok = "lockstep"\n', "launch.clok"),
    ('[launch]\nclock = "fast"\n', "launch.clock"),
    ("[launch]\nloss = true\n", "launch.loss"),
    ("[launch]\nlos = 1\n", "launch.los"),
    ('clock = "lockstep"\n', "launch"),
])
def test_bad_config_names_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_launch_config(str(path))
    assert err.value.field == field and str(path) in str(err.value)


def test_launch_with_a_bad_config_exits_2_before_starting(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[launch]\nspeed = "x"\n')
    assert main(["launch", "two-walls", "--config", str(path), "--out",
                 str(tmp_path / "run")]) == 2
    assert "launch.speed" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("flags", [["--loss", "0.05"], ["--tc", "0.3"]])
def test_lockstep_election_on_a_lossy_or_slow_radio_is_refused_before_starting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str]) -> None:
    """The default chain owner is the election; in lockstep each round must end within a
    step, which a lost message or T_c >= T cannot: refused, naming both ways out."""
    assert main(["launch", "two-walls", "--clock", "lockstep", *flags, "--out",
                 str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "--clock realtime" in err and "--chain supervisor" in err
    assert not (tmp_path / "run").exists()
