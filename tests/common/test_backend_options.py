"""Back-end options as structs: every back-end declares its ``Options``, the shipped configs' options
(the commented ones too) are all accepted, and a wrong one is one line naming it (no process)."""

from __future__ import annotations

import importlib
import re
import tomllib
from pathlib import Path

import msgspec
import pytest

from services.audio.talk import TalkOptions
from services.common.backends import BackendError, load_backend
from services.config import load_config
from services.common.options import BackendOptions, OptionError, read_options
from services.common.participant_feed import ParticipantFeed
from services.common.service import make_backend
from services.motion.backends.hardware import ServoOptions

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("audio", "range", "vision", "motion", "voice")
REGISTRIES = {service: importlib.import_module(f"services.{service}.backends").BACKENDS for service in SERVICES}
#: what the sensor and actuator services hand a back-end (services/common/sensor_service.py, actuator_service.py)
PROVIDED = {"participant", "bus", "robot"}


@pytest.mark.parametrize(("service", "name"), [(s, n) for s in SERVICES for n in sorted(REGISTRIES[s])])
def test_every_back_end_declares_a_frozen_options_struct_and_what_it_is_handed(service, name) -> None:
    cls = load_backend(service, name, REGISTRIES[service], "simulated")
    assert issubclass(cls.Options, BackendOptions)
    config = cls.Options.__struct_config__
    assert config.frozen and config.forbid_unknown_fields
    assert set(getattr(cls, "provided", ())) <= PROVIDED
    assert not set(cls.Options.__struct_fields__) & PROVIDED  # an option is never something the service hands over


def test_the_three_audio_back_ends_share_the_talk_options() -> None:
    talk = [load_backend("audio", name, REGISTRIES["audio"], "simulated") for name in ("hardware", "wav", "browser")]
    assert all(issubclass(cls.Options, TalkOptions) for cls in talk)
    assert [cls.Options.__name__ for cls in talk] == ["MicrophoneOptions", "WavOptions", "TalkOptions"]


def documented_options(text: str) -> dict[str, dict[str, object]]:
    """Each ``[<service>.options]`` table of a config file, its commented-out ``# name = value``
    lines (the documented ones) read as if they were set."""
    tables: dict[str, dict[str, object]] = {}
    service = None
    for line in text.splitlines():
        header = re.fullmatch(r"\[(\w+)\.options\]\s*", line)
        if header:
            service = header[1]
            tables[service] = {}
        elif line.startswith("["):
            service = None
        elif service is not None:
            setting = re.fullmatch(r"#?\s*(\w+ = .+)", line.strip())
            if setting:
                tables[service].update(tomllib.loads(setting[1]))
    return tables


@pytest.mark.parametrize("file", ["manami.toml", "robot.toml"])
def test_the_shipped_configs_options_are_all_accepted_by_their_back_ends(file) -> None:
    text = (ROOT / "deploy" / file).read_text()
    sections = tomllib.loads(text)
    tables = documented_options(text)
    assert set(tables) == set(SERVICES)
    for service, table in tables.items():
        assert table, f"{file}: [{service}.options] documents no option"
        # what is set is in what is documented (a commented line documents a default: the same value)
        assert sections[service].get("options", {}).items() <= table.items()
        cls = load_backend(service, sections[service].get("backend"), REGISTRIES[service], "simulated")
        options = read_options(f"{service}.options: {cls.__name__}", cls.Options, table)
        assert msgspec.structs.asdict(options).items() >= table.items()
        if file == "manami.toml":  # its values are the defaults
            assert options == cls.Options()


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"speed": 2, "size": 1}, "motion.options: ServoArms has no option 'size', 'speed'; it takes ['beat_seconds',"),
        (
            {"beat_seconds": "fast"},
            "motion.options: ServoArms: option 'beat_seconds' must be a number of at least 0, not 'fast'",
        ),
        (
            {"beat_seconds": -0.5},
            "motion.options: ServoArms: option 'beat_seconds' must be a number of at least 0, not -0.5",
        ),
        ({"frame_ms": 0}, "motion.options: ServoArms: option 'frame_ms' must be a number above 0, not 0"),
        ({"left_reversed": 1}, "motion.options: ServoArms: option 'left_reversed' must be true or false, not 1"),
        ({"left_pin": 1.5}, "motion.options: ServoArms: option 'left_pin' must be a whole number or a string, not 1.5"),
    ],
)
def test_a_wrong_option_is_one_line_naming_the_back_end_and_the_option(table, message) -> None:
    with pytest.raises(OptionError) as raised:
        read_options("motion.options: ServoArms", ServoOptions, table)
    assert str(raised.value).startswith(message) and "\n" not in str(raised.value)


def test_a_number_is_read_as_a_float_and_both_bounds_are_named() -> None:
    assert read_options("audio", TalkOptions, {"window_seconds": 2}).window_seconds == 2.0
    with pytest.raises(
        OptionError, match=r"^audio: option 'vad_threshold' must be a number above 0 and below 1, not 1$"
    ):
        read_options("audio", TalkOptions, {"vad_threshold": 1})


def test_make_backend_names_the_service_and_hands_over_only_what_the_back_end_takes(tmp_path) -> None:
    file = tmp_path / "c.toml"
    file.write_text("[audio.options]\ndelay = -1\n[vision.options]\ndelay = 0.5\n")
    config = load_config(file, environ={})
    with pytest.raises(
        BackendError,
        match=r"^audio.options: SimulatedTalkSensor: option 'delay' must be a number of at least 0, not -1$",
    ):
        make_backend("audio", config, REGISTRIES["audio"], participant=ParticipantFeed())
    feed = ParticipantFeed()
    vision = make_backend("vision", config, REGISTRIES["vision"], participant=feed, bus=config.bus, robot="r1")
    assert (vision.delay, vision.participant) == (0.5, feed)  # bus and robot are not the simulated sensor's
    with pytest.raises(BackendError, match=r"^voice.options: OrderedDict: the back-end declares no Options struct"):
        make_backend("voice", config, {"simulated": "collections:OrderedDict"})
