"""One configuration: defaults = deploy/manami.toml, overrides by environment and flags, bad values named."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from services.cli import build_parser
from services.common.config import ConfigError
from services.config import Config, config_from_args, load_config

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "manami.toml"


def test_the_documented_file_holds_exactly_the_defaults() -> None:
    assert load_config(DEPLOY, environ={}) == Config()


def test_file_then_environment_then_command_line(tmp_path) -> None:
    file = tmp_path / "robot.toml"
    file.write_text('robot = "r7"\n[learner]\nsteps = 3\n[learner.deadlines]\ntalk = 20\n')
    environ = {"MANAMI__LEARNER__STEPS": "5", "MANAMI__BUS__CONNECT": '["tcp/10.0.0.2:7447"]'}
    config = load_config(file, {"learner.deadlines.talk": 7.5}, environ=environ)
    assert config.robot == "r7"
    assert config.learner.steps == 5
    assert config.bus.connect == ("tcp/10.0.0.2:7447",)
    assert config.learner.deadlines.talk == 7.5
    assert config.learner.deadlines.distance == 2.0


def test_manami_config_names_the_file(tmp_path) -> None:
    file = tmp_path / "robot.toml"
    file.write_text('robot = "from_env"\n')
    assert load_config(environ={"MANAMI_CONFIG": str(file)}).robot == "from_env"


@pytest.mark.parametrize(
    ("text", "environ", "overrides", "named"),
    [
        ("[learner]\nsteps = -1\n", {}, {}, "learner.steps"),
        ("[learner]\nalgorithm = 'sarsa'\n", {}, {}, "learner.algorithm"),
        ("[learner.deadlines]\ntalk = 'long'\n", {}, {}, "learner.deadlines.talk"),
        ("[learner.params]\nalpha = 2\n", {}, {}, "learner.params.alpha"),
        ("[learner.params]\nuniform_probability = 0.5\n", {}, {}, "learner.params"),
        ("[bus]\nmode = 'satellite'\n", {}, {}, "bus.mode"),
        ("[audio]\nbackend = 3\n", {}, {}, "audio.backend"),
        ("[learner]\nstepz = 3\n", {}, {}, "stepz"),
        ("robot = 'two words'\n", {}, {}, "robot"),
    ],
)
def test_a_bad_value_names_the_field(tmp_path, text, environ, overrides, named) -> None:
    file = tmp_path / "bad.toml"
    file.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_config(file, overrides, environ=environ)
    assert named in str(error.value)
    assert str(error.value).startswith(f"{file}: ")


@pytest.mark.parametrize(
    ("environ", "overrides", "expected"),
    [
        (
            {"MANAMI__LEARNER__DURATION": "soon"},
            {},
            "$MANAMI__LEARNER__DURATION: learner.duration: Expected `float`, got `str`",
        ),
        (
            {},
            {"participant.person.recovery": 3},
            "the command line (participant.person.recovery=3): participant.person.recovery: Expected `float` <= 1.0",
        ),
        (
            {},
            {"learner.deadlines.talk": "abc"},
            "the command line (learner.deadlines.talk='abc'): learner.deadlines.talk: Expected `float`, got `str`",
        ),
    ],
)
@pytest.mark.parametrize("with_file", [False, True])
def test_a_bad_override_names_where_it_came_from_not_the_defaults_or_the_file(
    tmp_path, environ, overrides, expected, with_file
) -> None:
    file = tmp_path / "good.toml"
    file.write_text("[learner]\nsteps = 3\n")
    with pytest.raises(ConfigError) as error:
        load_config(file if with_file else None, overrides, environ=environ)
    assert str(error.value) == expected


@pytest.mark.parametrize(
    ("text", "overrides", "blamed"),
    [
        # manami up adds learner.data (--data) after every --set: the bad field's setter is blamed, not it
        ("", {"learner.nosuch": 1, "learner.data": "d"}, "the command line (learner.nosuch=1): learner: "),
        ("[learner]\nalgorithm = 'fracq'\n", {"learner.data": "d"}, "FILE: learner: learner.algorithm 'fracq'"),
        ("", {"learner.algorithm": "fracq", "learner.data": "d"}, "the command line (learner.algorithm='fracq'): "),
        ("[learner]\nnosuch = 1\n", {"learner.data": "d", "learner.steps": 2}, "FILE: learner: Object contains"),
        ("algorithm = 'fracq'\n", {"learner.data": "d"}, "FILE: top level: Object contains unknown field"),
    ],
)
def test_an_error_inside_a_section_blames_who_set_that_field_not_another_of_the_section(
    tmp_path, text, overrides, blamed
) -> None:
    file = tmp_path / "study.toml"
    file.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_config(file, overrides, environ={})
    assert str(error.value).startswith(blamed.replace("FILE", str(file))), error.value


@pytest.mark.process
def test_manami_up_names_the_set_flag_for_a_bad_value(tmp_path) -> None:
    """The example error of docs/robot.md ("Configuration"), as `manami up --set` gives it (no "defaults:")."""
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "up", "--set", "learner.deadlines.talk=abc", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        env={k: v for k, v in os.environ.items() if not k.startswith("MANAMI")},
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "manami up: the command line (learner.deadlines.talk='abc'): learner.deadlines.talk: Expected `float`, got `str`"
    )


def test_not_toml_names_the_file(tmp_path) -> None:
    file = tmp_path / "bad.toml"
    file.write_text("robot = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(file, environ={})


def test_command_line_flags_land_in_the_config(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("MANAMI_CONFIG", raising=False)
    args = build_parser().parse_args(
        ["run", "learner", "--connect", "tcp/192.168.1.9:7447", "--set", "learner.quiet=true", "--set", "robot=r9"]
    )
    from services.common.service import service_overrides

    config = config_from_args(args, service_overrides(args))
    assert config.bus.connect == ("tcp/192.168.1.9:7447",)
    assert config.learner.quiet is True
    assert config.robot == "r9"
    bad = build_parser().parse_args(["run", "learner", "--set", "learner.steps"])
    with pytest.raises(ConfigError, match="FIELD=VALUE"):
        config_from_args(bad)


@pytest.mark.parametrize("algorithm", ["frac", "q", "random", "egreedy", "ducb", "recovering"])
def test_every_registered_algorithm_is_a_valid_learner_algorithm(algorithm) -> None:
    assert load_config(overrides={"learner.algorithm": algorithm}, environ={}).learner.algorithm == algorithm


def test_an_unknown_algorithm_names_the_registrys_choices_and_resume_its_two() -> None:
    with pytest.raises(
        ConfigError,
        match="learner.algorithm 'sarsa' is unknown; expected one of frac, q, random, egreedy, ducb, recovering",
    ):
        load_config(overrides={"learner.algorithm": "sarsa"}, environ={})
    with pytest.raises(ConfigError, match="learner.resume"):
        load_config(overrides={"learner.resume": "always"}, environ={})
    assert load_config(overrides={"learner.resume": "override"}, environ={}).learner.resume == "override"
