"""Parameters of the driver (pure): one table, one validated config object.

:data:`PARAMETERS` lists every node parameter once as a
:class:`maglev_model.param_spec.ParamSpec` (name, default, description, unit,
range, read-only); the node declares them from it, each value is checked by
its row, and ``config/driver.yaml`` mirrors it. The rig's scales (what a code
or a count means) are not driver parameters: they are the ``scales`` section of
the plant file (``plant_file``), which the simulator and the board emulator
read too.  :func:`build_config` turns a name->value
mapping into a :class:`DriverConfig` and checks the rules that involve more
than one parameter, raising ``ParameterError`` ("<name> = <value>: expected
<rule>") so the node can reject a bad update with that reason.
"""
from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Tuple

from maglev_model.param_spec import ParamSpec
from maglev_model.params import default_params, load_params
from maglev_model.validation import ParameterError

from .conversions import Calibration, Scales

#: Every parameter of the driver node, once.
PARAMETERS: Tuple[ParamSpec, ...] = (
    # network: the only socket the driver opens, and the only peer it listens to
    ParamSpec("bind_address", "127.0.0.1", "local IPv4 address the driver binds its UDP socket to", read_only=True),
    ParamSpec("bind_port", 47001, "local UDP port the board sends samples to", "", 1, 65535, read_only=True),
    ParamSpec("board_address", "127.0.0.1", "IPv4 address of the board; datagrams from any other source are dropped", read_only=True),
    ParamSpec("board_port", 47002, "UDP port of the board (commands are sent there; samples must come from it)", "", 1, 65535, read_only=True),
    # link supervision
    ParamSpec("period", 1e-3, "expected board sampling period (the board reports its own; a mismatch is a warning)", "s", 1e-5, 0.1),
    ParamSpec("link_timeout", 0.02, "no valid sample for this long: link lost (diagnostics ERROR)", "s", 1e-3, 10.0),
    ParamSpec("late_tolerance", 5e-4, "a sample arriving this much later than the fastest one is counted late", "s", 1e-5, 1.0),
    ParamSpec("stale_age", 0.01, "a sample arriving this much later than the fastest one is dropped as stale", "s", 1e-4, 10.0),
    ParamSpec("receive_spin", 0.2, "the receive polls its socket from this fraction of the period before a "
              "sample is due until as long after, when its thread runs at a real-time policy (0, or normal "
              "scheduling: it sleeps until the datagram wakes it, 50-100 us later on a VM)", "", 0.0, 0.45, read_only=True),
    ParamSpec("reorder_window", 64, "an older seq within this many samples is out-of-order (dropped); further back is a board restart", "", 1, 1000000),
    # the rig's scales (converters, amplifiers, encoders): plant.yaml's ``scales`` section
    ParamSpec("plant_file", "", "plant parameter file whose scales section gives the board's converter, "
              "amplifier and encoder scales (\"\" = installed share/maglev_model/config/plant.yaml)",
              read_only=True),
    # calibration: value = gain * nominal + offset (may be changed while running)
    ParamSpec("calibration.current_gain", 1.0, "coil current gain correction", "", 0.5, 2.0),
    ParamSpec("calibration.current_offset", 0.0, "coil current offset correction", "A", -1.0, 1.0),
    ParamSpec("calibration.hall_gain", [1.0, 1.0, 1.0, 1.0], "Hall h1..h4 gain corrections", "", 0.5, 2.0, size=4),
    ParamSpec("calibration.hall_offset", [0.0, 0.0, 0.0, 0.0], "Hall h1..h4 offset corrections", "V", -1.0, 1.0, size=4),
    ParamSpec("calibration.slider_position_offset", [0.0, 0.0], "slider [ys, zs] position at zero encoder counts", "m", -10.0, 10.0, size=2),
    # command limits (clamped before conversion to DAC codes; clamps are counted)
    ParamSpec("limits.coil_voltage_min", -10.0, "lowest coil voltage sent", "V", -1000.0, 1000.0),
    ParamSpec("limits.coil_voltage_max", 10.0, "highest coil voltage sent", "V", -1000.0, 1000.0),
    ParamSpec("limits.slider_speed_max", 0.45, "largest slider speed command magnitude", "m/s", 0.0, 10.0),
    # behaviour
    ParamSpec("reenable_on_enable_edge", False, "treat an actuator_command enable false->true edge as the explicit re-enable after a board time-out"),
    ParamSpec("reenable_attempts", 20, "commands that carry the re-enable bit after one request (until the board confirms)", "", 1, 10000),
    ParamSpec("diagnostics_period", 1.0, "period of /diagnostics", "s", 0.05, 60.0, read_only=True),
    ParamSpec("log_interval", 1.0, "at most one log line per rejection reason per interval", "s", 0.01, 3600.0),
    ParamSpec("frame_id", "magnet", "frame_id of raw_sample headers"),
)

PARAMETER_NAMES = tuple(p.name for p in PARAMETERS)
DEFAULTS: Dict[str, Any] = {p.name: p.default for p in PARAMETERS}


@dataclass(frozen=True)
class DriverConfig:
    bind_address: str = "127.0.0.1"
    bind_port: int = 47001
    board_address: str = "127.0.0.1"
    board_port: int = 47002
    period: float = 1e-3
    link_timeout: float = 0.02
    late_tolerance: float = 5e-4
    stale_age: float = 0.01
    reorder_window: int = 64
    receive_spin: float = 0.2
    scales: Scales = field(default_factory=lambda: default_params().scales)
    plant_file: str = ""
    calibration: Calibration = Calibration()
    coil_voltage_min: float = -10.0
    coil_voltage_max: float = 10.0
    slider_speed_max: float = 0.45
    reenable_on_enable_edge: bool = False
    reenable_attempts: int = 20
    diagnostics_period: float = 1.0
    log_interval: float = 1.0
    frame_id: str = "magnet"

    @property
    def board_endpoint(self) -> Tuple[str, int]:
        return (self.board_address, self.board_port)


def _fail(name: str, value: Any, rule: str) -> ParameterError:
    return ParameterError(f"{name} = {value!r}: expected {rule}")


def _ipv4(name: str, value: str) -> str:
    try:
        return str(ipaddress.IPv4Address(value))
    except ValueError:
        raise _fail(name, value, "a literal IPv4 address (e.g. 127.0.0.1)") from None


def build_config(values: Mapping[str, Any] | None = None, scales: Scales | None = None) -> DriverConfig:
    """Validated DriverConfig from ``values`` (missing names take their default).

    ``scales``: the rig's scales; None reads them from ``plant_file`` (they do not
    change while the node runs: ``plant_file`` is read-only).
    """
    table = {p.name: p for p in PARAMETERS}
    v = dict(DEFAULTS)
    for name, value in (values or {}).items():
        if name not in table:
            raise _fail(name, value, "a known driver parameter")
        v[name] = value
    v = {name: table[name].checked(value) for name, value in v.items()}
    bind = _ipv4("bind_address", v["bind_address"])
    board = _ipv4("board_address", v["board_address"])
    if ipaddress.IPv4Address(board).is_unspecified:
        raise _fail("board_address", board, "a specific address (0.0.0.0 would accept any peer)")
    if v["late_tolerance"] > v["stale_age"]:
        raise _fail("late_tolerance", v["late_tolerance"], f"<= stale_age = {v['stale_age']}")
    if v["link_timeout"] < 2 * v["period"]:
        raise _fail("link_timeout", v["link_timeout"], f">= 2 * period = {2 * v['period']}")
    if v["limits.coil_voltage_min"] >= v["limits.coil_voltage_max"]:
        raise _fail("limits.coil_voltage_min", v["limits.coil_voltage_min"],
                    f"< limits.coil_voltage_max = {v['limits.coil_voltage_max']}")
    cal = Calibration(
        current_gain=v["calibration.current_gain"],
        current_offset=v["calibration.current_offset"],
        hall_gain=tuple(v["calibration.hall_gain"]),
        hall_offset=tuple(v["calibration.hall_offset"]),
        slider_position_offset=tuple(v["calibration.slider_position_offset"]),
    )
    return DriverConfig(
        bind_address=bind, bind_port=v["bind_port"],
        board_address=board, board_port=v["board_port"],
        period=v["period"], link_timeout=v["link_timeout"],
        late_tolerance=v["late_tolerance"], stale_age=v["stale_age"],
        reorder_window=v["reorder_window"], receive_spin=v["receive_spin"], calibration=cal,
        scales=load_params(v["plant_file"] or None).scales if scales is None else scales,
        plant_file=v["plant_file"],
        coil_voltage_min=v["limits.coil_voltage_min"],
        coil_voltage_max=v["limits.coil_voltage_max"],
        slider_speed_max=v["limits.slider_speed_max"],
        reenable_on_enable_edge=v["reenable_on_enable_edge"],
        reenable_attempts=v["reenable_attempts"],
        diagnostics_period=v["diagnostics_period"],
        log_interval=v["log_interval"], frame_id=v["frame_id"],
    )


def flatten_yaml(section: Mapping[str, Any]) -> Dict[str, Any]:
    """Nested YAML mapping -> dotted ROS parameter names (:func:`maglev_model.params.flatten_parameters`)."""
    from maglev_model.params import flatten_parameters

    return flatten_parameters(section)
