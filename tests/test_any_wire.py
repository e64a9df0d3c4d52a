"""Any wire in every command (issue 21, must 3): `identify` and `demo` take a simulated plugin
backend (`--backend module:Class`) with `--options` (inline JSON or TOML, or a file), as `sim`
and `evaluate` do; bad options are refused first, naming the flag and the backend."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from smactl.cli import main
from smactl.cli.commands.common import read_options
from smactl.runlog import RunData

RIG = "scenario_rig:PlantRig"


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ('{"seed": 3, "preset": "flexinol_90c"}', {"seed": 3, "preset": "flexinol_90c"}),
        ('seed = 3\npreset = "flexinol_90c"', {"seed": 3, "preset": "flexinol_90c"}),
        ("seed = 3", {"seed": 3}),
    ],
)
def test_options_inline(text: str, want: dict[str, object]) -> None:
    assert read_options(text) == want


def test_options_from_files(tmp_path: Path) -> None:
    (tmp_path / "o.toml").write_text("seed = 4\n[nested]\nk = 1.5\n")
    (tmp_path / "o.json").write_text('{"seed": 4}')
    assert read_options(str(tmp_path / "o.toml")) == {"seed": 4, "nested": {"k": 1.5}}
    assert read_options(str(tmp_path / "o.json")) == {"seed": 4}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("seed =", "--options 'seed =': neither a JSON object nor TOML"),
        ("[1, 2]", "neither a JSON object nor TOML"),
        ('{"seed": 3', "neither a JSON object nor TOML"),
    ],
)
def test_bad_options_are_one_line(
    text: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        read_options(text)
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_identify_a_plugin_wire_with_options(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "m.json"
    args = ["identify", "--backend", RIG, "--options", "seed = 5", "--levels", "3"]
    assert main([*args, "--starts", "1", "--quiet", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["foa"]["curves"]
    run = RunData.from_mcap(out.with_suffix(".mcap"))
    assert run.run_info["backend"] == RIG
    capsys.readouterr()
    # The options reach the backend's constructor: a key it does not take is its refusal.
    bad = ["identify", "--backend", RIG, "--options", "bogus = 1", "--out", str(tmp_path / "x")]
    with pytest.raises(SystemExit) as e:
        main(bad)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "unexpected keyword argument 'bogus'" in err and RIG in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--options", "seed = 1"], "--options is for a module:Class backend"),
        (["--config", "c.toml", "--options", "seed = 1"], "--options cannot be combined"),
    ],
)
def test_identify_refuses_options_where_they_mean_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture, extra: list[str], message: str
) -> None:
    (tmp_path / "c.toml").write_text("")
    args = [a if a != "c.toml" else str(tmp_path / "c.toml") for a in extra]
    with pytest.raises(SystemExit):
        main(["identify", *args, "--out", str(tmp_path / "m.json")])
    assert message in capsys.readouterr().err


def test_demo_refuses_a_plugin_it_cannot_build_before_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "demo"
    with pytest.raises(SystemExit) as e:
        main(["demo", "--backend", RIG, "--options", '{"bogus": 1}', "--out", str(out)])
    assert e.value.code == 2 and "unexpected keyword argument 'bogus'" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit):
        main(["demo", "--options", "seed = 1", "--out", str(out)])
    assert "--options needs --backend" in capsys.readouterr().err
