"""Config and model validation: every bad case gives one clear message naming file and key,
through ``jaxmanip grasp`` (exit status 2, no traceback)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from _planner_cases import run_cli

from jaxmanip.cli import main
from jaxmanip.config import DEFAULT_CONFIG, load_config, parse_config
from jaxmanip.errors import ConfigError

URDF = DEFAULT_CONFIG.parent / "hands" / "yashima3f.urdf"


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def dump(data: dict) -> str:
    out = []
    for sec, table in data.items():
        if not isinstance(table, dict):
            out.append(f"{sec} = {_toml_value(table)}")
            continue
        out.append(f"[{sec}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(out) + "\n"


def base_data() -> dict:
    data = tomllib.loads(DEFAULT_CONFIG.read_text())
    data["hand"]["urdf"] = str(URDF)
    return data


def run_grasp(tmp_path: Path, text: str, capsys) -> tuple[int, str]:
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    rc = main(["grasp", "--config", str(path)])
    err = capsys.readouterr().err
    return rc, err


def test_default_config_loads():
    cfg = load_config()
    assert cfg.object.radii == (0.2, 0.2, 0.16)
    assert cfg.object.mass == 1.0 and cfg.contact.friction == 0.5
    assert cfg.task.goal_angle_deg == 30.0 and cfg.trajectory.dT == 1.0
    assert Path(cfg.hand.urdf).is_file()
    d = cfg.to_dict()
    assert set(d) == {
        "hand",
        "object",
        "contact",
        "world",
        "task",
        "grasp",
        "trajectory",
        "planner",
        "solver",
        "cost",
        "replay",
        "tasks",
    }
    # round trip: the resolved mapping validates to the same config
    assert parse_config(d, cfg.path) == cfg


def _set(data, key, value):
    sec, k = key.split(".")
    data[sec][k] = value
    return data


def _del(data, key):
    if "." in key:
        sec, k = key.split(".")
        del data[sec][k]
    else:
        del data[key]
    return data


CASES = [
    # (mutate, key named, fragment of the message)
    (lambda d: _set(d, "object.mass", -1.0), "object.mass", "must be > 0"),
    (lambda d: _set(d, "object.mass", 0), "object.mass", "must be > 0"),
    (lambda d: _set(d, "object.radii", [0.2, 0.0, 0.16]), "object.radii[1]", "must be > 0"),
    (lambda d: _set(d, "object.radii", [0.2, 0.2]), "object.radii", "expected 3 numbers"),
    (lambda d: _set(d, "trajectory.steps", 0), "trajectory.steps", "must be >= 21"),
    (lambda d: _set(d, "trajectory.steps", 51.5), "trajectory.steps", "expected an integer"),
    (lambda d: _set(d, "contact.friction", 0.0), "contact.friction", "must be > 0"),
    (lambda d: _set(d, "contact.friction", "high"), "contact.friction", "expected a number"),
    (
        lambda d: _set(d, "trajectory.random_dT", 1),
        "trajectory.random_dT",
        "expected true or false",
    ),
    (lambda d: _set(d, "contact.f_max", 0.05), "contact.f_max", "must be > contact.f_min"),
    (lambda d: _set(d, "task.goal_axis", [0, 0, 0]), "task.goal_axis", "non-zero"),
    (lambda d: _set(d, "cost.torque_weights", [1.0, 1.0]), "cost.torque_weights", "needs 9 values"),
    (lambda d: _set(d, "grasp.q_guess_deg", [0.0] * 8), "grasp.q_guess_deg", "needs 9 values"),
    (lambda d: _del(d, "object.mass"), "object.mass", "missing key"),
    (lambda d: _del(d, "solver"), "solver", "missing section"),
    (lambda d: _set(d, "object.colour", "red"), "object.colour", "unknown key"),
    (lambda d: {**d, "extra": {"a": 1}}, "extra", "unknown section"),
    (lambda d: _set(d, "hand.urdf", "/nonexistent/hand.urdf"), "hand.urdf", "not found"),
    (lambda d: _set(d, "hand.effort", 0.0), "hand.effort", "must be > 0"),
    (lambda d: _set(d, "hand.tip_cap_deg", 120.0), "hand.tip_cap_deg", "must be <= 90"),
    # the paper's hand has plates: a round tip's setting names itself
    (lambda d: _set(d, "hand.tip_axis", [1.0, 0.0, 0.0]), "hand.tip_axis", "no round fingertips"),
    (lambda d: _set(d, "object.exponent", 1.5), "object.exponent", "must be >= 2"),
    (lambda d: _set(d, "object.exponent", 12.0), "object.exponent", "must be <= 10"),
    # flat faces need round tips: the paper's plates are refused
    (lambda d: _set(d, "object.exponent", 4.0), "object.exponent", "needs round fingertips"),
]


@pytest.mark.parametrize("mutate,key,fragment", CASES, ids=[c[1] + ":" + c[2] for c in CASES])
def test_bad_config_through_cli(tmp_path, capsys, mutate, key, fragment):
    rc, err = run_grasp(tmp_path, dump(mutate(base_data())), capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "cfg.toml" in lines[0]
    assert f": {key}: " in lines[0], lines[0]
    assert fragment in lines[0]
    assert "Traceback" not in err


def test_malformed_toml(tmp_path, capsys):
    rc, err = run_grasp(tmp_path, "[object\nmass = 1\n", capsys)
    assert rc == 2 and "cfg.toml" in err and "malformed TOML" in err


def test_missing_config_file(tmp_path, capsys):
    rc = main(["grasp", "--config", str(tmp_path / "nope.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.toml" in err and "not found" in err


def test_urdf_without_plate(tmp_path, capsys):
    text = URDF.read_text()
    # drop the collision box of finger 2's last link
    start = text.index("<collision>", text.index('<link name="f2_link3">'))
    end = text.index("</collision>", start) + len("</collision>")
    bad = tmp_path / "noplate.urdf"
    bad.write_text(text[:start] + text[end:])
    data = _set(base_data(), "hand.urdf", str(bad))
    rc, err = run_grasp(tmp_path, dump(data), capsys)
    assert rc == 2
    assert (
        "hand.urdf" in err
        and "noplate.urdf" in err
        and "f2_link3" in err
        and "collision <box>" in err
    )


def test_malformed_urdf(tmp_path, capsys):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'>")
    rc, err = run_grasp(tmp_path, dump(_set(base_data(), "hand.urdf", str(bad))), capsys)
    assert rc == 2 and "bad.urdf" in err and "malformed URDF" in err


def test_parse_config_error_type():
    data = _set(base_data(), "object.mass", -2.0)
    with pytest.raises(ConfigError) as ei:
        parse_config(data, "x.toml")
    assert ei.value.key == "object.mass" and ei.value.file == "x.toml"


def test_cli_exit_status_and_no_traceback(tmp_path):
    """The installed entry point, as a user runs it: one line on stderr, status 2."""
    path = tmp_path / "cfg.toml"
    path.write_text(dump(_set(base_data(), "object.mass", -1.0)))
    r = run_cli(["grasp", "--config", path], timeout=120)
    assert r.returncode == 2
    assert (
        r.stderr.strip().count("\n") == 0
        and "object.mass" in r.stderr
        and "Traceback" not in r.stderr
    )


def test_writable_file_and_folder_name_the_option(tmp_path):
    from jaxmanip.errors import JaxmanipError, writable_file, writable_folder

    assert writable_file(tmp_path / "a.npz", "--out") == tmp_path / "a.npz"
    for bad, msg in [
        (tmp_path / "no" / "a.npz", "does not exist"),
        (tmp_path, "is a folder"),
    ]:
        with pytest.raises(JaxmanipError, match=f"^--out {bad}: .*{msg}"):
            writable_file(bad, "--out")
    made = writable_folder(tmp_path / "x" / "y", "--cache")
    assert made.is_dir()
    (tmp_path / "f").write_text("")
    with pytest.raises(JaxmanipError, match="^--cache .*cannot create it"):
        writable_folder(tmp_path / "f" / "sub", "--cache")
