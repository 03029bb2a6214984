"""Daemon configuration: validation, environment overrides, the shipped examples."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmd.config import ConfigError, apply_env, load_config, parse_config
from swarmd.settings import CoreSettings

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "deploy" / "examples").glob("*.toml"))
BASE = {"swarm": "s1", "agent": "r1"}


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_shipped_examples_parse(path: Path) -> None:
    config = load_config(path, environ={})
    assert config.agent and config.swarm


def test_defaults_are_a_simulated_rover() -> None:
    config = parse_config(dict(BASE), environ={})
    assert config.vehicle.backend == "sim"
    assert config.loop.rate_hz == 10.0 and config.zenoh.lease_ms == 1000


def test_environment_overrides_fields() -> None:
    env = {
        "SWARMD_AGENT": "r2",
        "SWARMD_LOOP__RATE_HZ": "5",
        "SWARMD_DATA_DIR": "/tmp/x",
        "SWARMD_ZENOH__CONNECT": '["tcp/10.0.0.2:7447"]',
        "OTHER": "1",
    }
    config = parse_config(dict(BASE), environ=env)
    assert config.agent == "r2" and config.loop.rate_hz == 5.0
    assert str(config.data_dir) == "/tmp/x" and config.zenoh.connect == ("tcp/10.0.0.2:7447",)
    assert apply_env({"a": {"b": 1}}, {"SWARMD_A__C": "x"}) == {"a": {"b": 1, "c": "x"}}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"swarm": "s1"}, "agent: Field required"),
        ({**BASE, "agent": "bad/id"}, "agent: String should match pattern"),
        ({**BASE, "loop": {"rate_hz": 0}}, "loop.rate_hz: Input should be greater than 0"),
        ({**BASE, "loop": {"rate_hz": 10, "ck_publish_hz": 20}}, "ck_publish_hz cannot exceed"),
        ({**BASE, "role": "pilot"}, "role 'pilot' is not in the role table"),
        ({**BASE, "vehicle": {"backend": "mavlink"}}, "needs a [vehicle.mavlink] section"),
        (
            {**BASE, "vehicle": {"backend": "mavlink", "mavlink": {}}},
            "needs the workspace on the globe",
        ),
        ({**BASE, "workspace": {"width_m": 10}}, "needs both width_m and height_m"),
        (
            {**BASE, "workspace": {"sw_lat": 1, "sw_lon": 1, "ne_lat": 0, "ne_lon": 2}},
            "must lie south and west",
        ),
        ({**BASE, "vehicle": {"sim": {"start_m": [50, 1]}}}, "lies outside the workspace"),
        ({**BASE, "zenoh": {"acl": {"robots": ["r1"]}}}, "[zenoh.acl] needs [zenoh.tls]"),
        ({**BASE, "typo": 1}, "typo: unknown field"),
        ({**BASE, "roles": {"scout": {"on_ee": "attract"}}}, "scout"),
        # Absurd planner lengths (metres typed as millimetres, a sign slip): refused.
        (
            {**BASE, "planner": {"min_separation_m": 1000.0}},
            "planner.min_separation_m: Input should be less than or equal to 50",
        ),
        (
            {**BASE, "planner": {"robot_radius_m": 300.0}},
            "planner.robot_radius_m: Input should be less than or equal to 10",
        ),
        ({**BASE, "planner": {"margin_m": 1e308}}, "planner.margin_m: Input should be less"),
        ({**BASE, "planner": {"yield_margin_m": -1.0}}, "planner.yield_margin_m: Input should"),
        ({**BASE, "planner": {"margin_m": float("nan")}}, "planner.margin_m"),
        ({**BASE, "planner": {"horizon_s": 1e9}}, "planner.horizon_s: Input should be less"),
        (
            {**BASE, "workspace": {"width_m": 8, "height_m": 8}, "planner": {"robot_radius_m": 4}},
            "leaves no room in the 8 m x 8 m workspace",
        ),
    ],
)
def test_bad_config_names_the_field(data: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(data, environ={})
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_role_table_extends_from_config() -> None:
    config = parse_config(
        {**BASE, "role": "scout", "roles": {"scout": {"on_ee": "ignore", "on_dd": "avoid"}}},
        environ={},
    )
    assert config.role_table()["scout"].on_dd == "avoid"


def test_rate_limits_come_from_the_limits_table() -> None:
    from swarmd import rate_limits

    assert parse_config(dict(BASE), environ={}).limits.events_per_s == rate_limits.EVENT_RATE_HZ
    config = parse_config(
        {**BASE, "limits": {"events_per_s": 50.0, "event_burst": 5000}}, environ={}
    )
    assert (config.limits.events_per_s, config.limits.event_burst) == (50.0, 5000)
    with pytest.raises(ConfigError, match="limits"):
        parse_config({**BASE, "limits": {"events_per_s": 0}}, environ={})


def _every_value_changed() -> dict[str, object]:
    """A config in which every value `CoreSettings.from_config` reads differs from BASE's."""
    return {
        "swarm": "s2",
        "agent": "r2",
        "role": "dd_blocker",
        "controller": "smc",
        "k": 7,
        "memory_s": 33.0,
        "controller_options": {"horizon": 5.0},
        "workspace": {"width_m": 31.0, "height_m": 17.0},
        "dynamics": {"model": "single_integrator", "max_speed_mps": 2.5},
        "loop": {
            "rate_hz": 7.0,
            "ck_publish_hz": 3.0,
            "state_publish_hz": 4.0,
            "peer_timeout_s": 9.0,
            "sync_period_s": 4.5,
        },
        "limits": {
            "events_per_s": 11.0,
            "event_burst": 12.0,
            "commands_per_s": 13.0,
            "command_burst": 14.0,
            "control_per_s": 15.0,
            "control_burst": 16.0,
        },
        "planner": {
            "enabled": False,
            "min_separation_m": 2.0,
            "robot_radius_m": 0.4,
            "margin_m": 0.2,
            "yield_margin_m": 0.5,
            "horizon_s": 3.0,
            "dd_keep_out_sigmas": 2.0,
        },
        "vehicle": {"model": {"decel_max": 2.2}},
        "zones": [{"id": "z1", "polygon": [[0.1, 0.1], [0.4, 0.1], [0.4, 0.4]]}],
    }


def test_core_settings_take_every_field_from_the_config() -> None:
    """A field added to CoreSettings must be read by `from_config` (so two configs that
    differ everywhere give settings that differ in it) or named in NOT_FROM_CONFIG."""
    from dataclasses import fields

    from swarmd.settings import NOT_FROM_CONFIG, CoreSettings

    plain = CoreSettings.from_config(parse_config(dict(BASE), environ={}))
    changed = CoreSettings.from_config(
        parse_config(_every_value_changed(), environ={}),
        trust_anchor="-----BEGIN CERTIFICATE-----",
        clock_offset=12.5,
    )
    names = {f.name for f in fields(CoreSettings)}
    assert set(NOT_FROM_CONFIG) <= names, "NOT_FROM_CONFIG names a field CoreSettings lacks"
    same = sorted(
        name
        for name in names - set(NOT_FROM_CONFIG)
        if repr(getattr(plain, name)) == repr(getattr(changed, name))
    )
    assert same == [], f"CoreSettings fields not read from the config: {same}"
    assert changed.rate_hz == 7.0 and changed.decel_mps2 == 2.2 and changed.k == 7
    assert changed.workspace.width == 31.0 and changed.no_go_zones[0][1] == (0.4, 0.1)


@pytest.mark.parametrize(
    "options",
    [
        {"horizon": 1e308},
        {"horizon": 2**63},
        {"horizon": 0},
        {"R": 1e-300},
        {"R": 1e308},
        {"barrier_weight": -1.0},
        {"max_turn": 1e308},
        {"peer_prediction": 1e308},
        {"peer_prediction": 50.000001},
        {"blend": float("nan")},
        {"no_such_option": 1.0},
    ],
)
def test_controller_options_are_bounded(options: dict[str, float]) -> None:
    # A robot refuses such a config at start, in one line, instead of allocating a horizon of
    # 1e308 steps or failing inside the controller with a TypeError.
    with pytest.raises(ConfigError, match="controller_options"):
        parse_config({**BASE, "controller_options": options}, environ={})


def test_controller_options_reach_the_core_as_given() -> None:
    config = parse_config({**BASE, "controller_options": {"horizon": 16, "R": 0.5}}, environ={})
    assert CoreSettings.from_config(config).controller_options == {"horizon": 16.0, "R": 0.5}
    assert CoreSettings.from_config(parse_config(BASE, environ={})).controller_options == {}


def test_the_process_variables_are_not_config_fields() -> None:
    from swarmd.startup_env import PROCESS_VARIABLES

    env = dict.fromkeys(PROCESS_VARIABLES, "1")
    assert parse_config(dict(BASE), environ=env) == parse_config(dict(BASE), environ={})
