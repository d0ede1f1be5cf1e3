"""Load and validate YAML configs into :class:`~motiond.config.schema.Config` (docs/interface.md, §9).

Every value is checked for type, range and shape, unknown keys are rejected, unit suffixes are
converted to SI, and cross-field rules (length range, pressure order, reachable neutral pose)
are checked. Errors name the file, the key path and what was expected.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from motiond.config.schema import Config
from motiond.config.units import SUFFIXES, split_suffix, unit_name


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats: ``2.0e7`` and ``1e-5`` are numbers, not strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def parse_yaml(text: str) -> Any:
    """A YAML document with the safe loader and YAML 1.2 floats."""
    return yaml.load(text, Loader=_Loader)


#: what ``limits.filter_reaction`` accepts (docs/safety.md)
FILTER_REACTIONS = ("warning", "park")


class ConfigError(ValueError):
    """A config that cannot be used; the message names the key path and what was wrong."""


def _fields(cls: type) -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _suggest(key: str, options: list[str]) -> str:
    close = difflib.get_close_matches(key, options, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"{hint}; expected one of: {', '.join(sorted(options))}"


def _expected(meta: Mapping[str, Any]) -> str:
    unit = unit_name(meta["quantity"])
    what = {"int": "an integer", "bool": "true or false", "str": "a string"}.get(
        meta["kind"], "a number"
    )
    if meta["kind"] == "array":
        what = f"an array of shape {meta['shape']}"
    if meta["kind"] == "mapping":
        what = "a mapping"
    if meta["kind"] == "strings":
        what = "a list of strings"
    rng = ""
    if meta["lo"] is not None or meta["hi"] is not None:
        lo = "(-inf" if meta["lo"] is None else f"{meta['lo']:g}"
        hi = "inf)" if meta["hi"] is None else f"{meta['hi']:g}]"
        opening = "" if meta["lo"] is None else ("(" if meta["lo_open"] else "[")
        rng = f" in {opening}{lo}, {hi}"
    return f"{what}{rng}{' ' + unit if unit else ''}"


def _number(path: str, value: Any, meta: Mapping[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path}: expected {_expected(meta)}, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(f"{path}: expected a finite number, got {value!r}")
    return out


def _check_range(path: str, value: float, meta: Mapping[str, Any], shown: Any) -> None:
    lo, hi = meta["lo"], meta["hi"]
    below = lo is not None and (value <= lo if meta["lo_open"] else value < lo)
    if below or (hi is not None and value > hi):
        raise ConfigError(f"{path}: {shown!r} is out of range; expected {_expected(meta)}")


def _convert(path: str, value: Any, meta: Mapping[str, Any], factor: float) -> Any:
    """One value, checked against its field's metadata and converted to SI."""
    kind = meta["kind"]
    if value is None:
        if meta["optional"]:
            return None
        raise ConfigError(f"{path}: expected {_expected(meta)}, got null")
    if kind == "float":
        si = _number(path, value, meta) * factor
        _check_range(path, si, meta, value)
        return si
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected {_expected(meta)}, got {value!r}")
        _check_range(path, float(value), meta, value)
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{path}: expected a non-empty string, got {value!r}")
        return value
    if kind == "strings":
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise ConfigError(f"{path}: expected a list of non-empty strings, got {value!r}")
        return list(value)
    if kind == "mapping":
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        return dict(value)
    if kind == "array":
        try:
            arr = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(
                f"{path}: expected {_expected(meta)} of numbers, got {value!r}"
            ) from None
        if arr.shape != tuple(meta["shape"]) or any(isinstance(v, bool) for v in np.ravel(value)):
            raise ConfigError(f"{path}: expected {_expected(meta)}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{path}: every element must be finite")
        arr = arr * factor
        for k, element in enumerate(np.ravel(arr)):  # every element within [lo, hi]
            _check_range(f"{path}[{k}]", float(element), meta, float(element))
        arr.setflags(write=False)
        return arr
    raise AssertionError(f"unknown kind {kind}")  # pragma: no cover - schema error


def _section(path: str, cls: type, raw: Any) -> Any:
    """One section mapping -> its dataclass."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of keys, got {raw!r}")
    fields = _fields(cls)
    known = frozenset(fields)
    values: dict[str, Any] = {}
    source: dict[str, str] = {}
    for key, value in raw.items():
        if not isinstance(key, str):
            raise ConfigError(f"{path}: key {key!r} is not a string")
        name, suffix = split_suffix(key, known)
        if name not in fields:
            raise ConfigError(f"{path}.{key}: unknown key{_suggest(key, list(fields))}")
        meta = fields[name].metadata
        factor = 1.0
        if suffix is not None:
            quantity, factor = SUFFIXES[suffix]
            if quantity != meta["quantity"]:
                expected = unit_name(meta["quantity"]) or "dimensionless"
                raise ConfigError(
                    f"{path}.{key}: suffix _{suffix} is for {quantity.replace('_', ' ')} values, but "
                    f"{name} is {meta['quantity'] or 'dimensionless'} ({expected})"
                )
        if name in values:
            raise ConfigError(f"{path}.{key}: {name} is already given as {path}.{source[name]}")
        values[name] = _convert(f"{path}.{key}", value, meta, factor)
        source[name] = key
    return cls(**values)


def _check_driver(config: Config, where: str) -> None:
    """``driver.name`` is registered and its class accepts ``driver.options``."""
    from drivers import DriverError, driver_class

    try:
        cls = driver_class(config.driver.name)
    except DriverError as exc:
        raise ConfigError(f"{where}driver.name: {exc}") from None
    try:
        cls.validate_options(dict(config.driver.options))
    except ValueError as exc:
        raise ConfigError(f"{where}driver.options.{exc}") from None


def _check_zenoh(config: Config, where: str) -> None:
    """``zenoh.session`` and ``zenoh.listen`` make a Zenoh config (a misspelled key, a bad
    endpoint): checked by Zenoh itself, the message without its Rust source location."""
    from motiond.edge.bridge import BridgeError, zenoh_config

    try:
        zenoh_config(config.zenoh)
    except BridgeError as exc:
        raise ConfigError(f"{where}{strip_source_location(str(exc))}") from None


def strip_source_location(message: str) -> str:
    """A Zenoh error's first line without the Rust source path it ends with."""
    lines = message.strip().splitlines()
    first = lines[0] if lines else message
    return re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", first).rstrip(".")


def _cross_checks(config: Config, where: str) -> None:
    """Rules between fields, each error naming the keys involved."""
    act, pu, lim = config.actuators, config.power_unit, config.limits
    if act.length_min >= act.length_max:
        raise ConfigError(f"{where}actuators: length_min must be below length_max")
    if act.rod >= act.bore:
        raise ConfigError(f"{where}actuators: rod must be thinner than bore")
    if lim.condition_clamp >= lim.condition_trip:
        raise ConfigError(f"{where}limits: condition_clamp must be below condition_trip")
    if lim.filter_reaction not in FILTER_REACTIONS:
        raise ConfigError(
            f"{where}limits.filter_reaction: expected one of {', '.join(FILTER_REACTIONS)}, "
            f"got {lim.filter_reaction!r}"
        )
    if not lim.supply_pressure_plausible_min < lim.supply_pressure_low:
        raise ConfigError(
            f"{where}limits: supply_pressure_plausible_min must be below supply_pressure_low"
        )
    if not lim.supply_pressure_high < lim.supply_pressure_plausible_max:
        raise ConfigError(
            f"{where}limits: supply_pressure_plausible_max must be above supply_pressure_high"
        )
    if not lim.fluid_temperature_plausible_min_c < lim.fluid_temperature_plausible_max_c:
        raise ConfigError(
            f"{where}limits: fluid_temperature_plausible_min_c must be below "
            "fluid_temperature_plausible_max_c"
        )
    if pu.relief_pressure >= lim.pressure_diff_plausible:
        raise ConfigError(
            f"{where}limits.pressure_diff_plausible must be above power_unit.relief_pressure "
            "(|blind - rod end| reaches the relief setting)"
        )
    if not lim.supply_pressure_low < pu.supply_pressure < lim.supply_pressure_high:
        raise ConfigError(
            f"{where}power_unit.supply_pressure must lie between limits.supply_pressure_low "
            "and limits.supply_pressure_high"
        )
    if pu.relief_pressure <= pu.supply_pressure:
        raise ConfigError(f"{where}power_unit: relief_pressure must be above supply_pressure")
    if pu.accumulator_count and pu.accumulator_precharge >= pu.supply_pressure:
        raise ConfigError(f"{where}power_unit: accumulator_precharge must be below supply_pressure")
    timing, loop_period = config.timing, 1.0 / config.loop.rate_hz
    watchdog_period = 1.0 / config.watchdog.rate_hz
    if not timing.output_timeout >= 2 * loop_period:
        raise ConfigError(
            f"{where}timing.output_timeout ({timing.output_timeout * 1e3:g} ms) must be at least "
            f"two loop periods ({2e3 * loop_period:g} ms at loop.rate_hz {config.loop.rate_hz:g})"
        )
    if not timing.heartbeat_timeout >= 2 * loop_period + 3 * watchdog_period:
        raise ConfigError(
            f"{where}timing.heartbeat_timeout ({timing.heartbeat_timeout * 1e3:g} ms) must be at "
            f"least two loop periods plus three watchdog periods "
            f"({1e3 * (2 * loop_period + 3 * watchdog_period):g} ms)"
        )
    _cueing_checks(config, where)
    _hosts_checks(config, where)
    _check_driver(config, where)
    _check_zenoh(config, where)
    try:
        geometry = config.geometry.geometry()
    except ValueError as exc:
        raise ConfigError(f"{where}geometry: {exc}") from None
    from motiond.kinematics.stewart import condition_number, inverse_kinematics, jacobian

    lengths = inverse_kinematics(geometry, geometry.neutral)
    for i, length in enumerate(lengths):
        if not act.length_min <= length <= act.length_max:
            raise ConfigError(
                f"{where}geometry: actuator {i + 1} is {length:.4f} m long at the neutral pose, "
                f"outside actuators.length_min..length_max ({act.length_min:g}..{act.length_max:g} m)"
            )
    cond = condition_number(jacobian(geometry, geometry.neutral))
    if not cond < lim.condition_clamp:
        raise ConfigError(
            f"{where}geometry: the neutral pose is (near) singular: cond(J) = {cond:.3g}, "
            f"limits.condition_clamp is {lim.condition_clamp:g}"
        )


def _cueing_checks(config: Config, where: str) -> None:
    """The cueing section's rules (docs/cueing.md): algorithm name, positive arrays."""
    cue = config.cueing
    if cue.algorithm not in ("classical", "optimal"):
        raise ConfigError(
            f"{where}cueing.algorithm: expected classical or optimal, got {cue.algorithm!r}"
        )
    positive = (
        "scale",
        "specific_force_limit",
        "angular_velocity_limit",
        "translation_frequency",
        "translation_damping",
        "translation_third_order_frequency",
        "rotation_frequency",
        "rotation_damping",
        "translation_limit",
        "rotation_limit",
        "velocity_limit",
        "acceleration_limit",
    )
    for name in positive:
        values = getattr(cue, name)
        if not np.all(values > 0.0):
            raise ConfigError(
                f"{where}cueing.{name}: every element must be positive, got {values.tolist()}"
            )
    if not np.all(cue.optimal_weights >= 0.0) or not cue.optimal_weights[0] > 0.0:
        raise ConfigError(
            f"{where}cueing.optimal_weights: expected 9 weights >= 0 with the first > 0, "
            f"got {cue.optimal_weights.tolist()}"
        )
    if not np.all(cue.rotation_limit < math.pi / 4) or not np.all(cue.translation_limit <= 1.0):
        raise ConfigError(
            f"{where}cueing: translation_limit must be <= 1 m and rotation_limit < 45°"
        )


def parse_udp_endpoint(text: str) -> tuple[str, int]:
    """``ADDR:PORT`` (``[ADDR]:PORT`` for IPv6) as an IP literal and a port in 1..65535;
    ValueError naming what is wrong."""
    import ipaddress

    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{text!r}: expected ADDR:PORT, e.g. 127.0.0.1:9991")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        address = str(ipaddress.ip_address(host))
    except ValueError:
        raise ValueError(f"{text!r}: {host!r} is not an IP address") from None
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r}: port {port!r} is not in 1..65535")
    return address, int(port)


def _hosts_checks(config: Config, where: str) -> None:
    """The hosts section's rules (docs/hosts.md): endpoints, addresses, names."""
    import ipaddress

    from motiond.edge.protocol import CLIENT_NAME

    hosts = config.hosts
    for prefix in ("moog", "telemetry"):
        key = f"{where}hosts.{prefix}"
        try:
            parse_udp_endpoint(getattr(hosts, f"{prefix}_listen"))
        except ValueError as exc:
            raise ConfigError(f"{key}_listen: {exc}") from None
        allowed = getattr(hosts, f"{prefix}_allowed_hosts")
        for i, address in enumerate(allowed):
            try:
                ipaddress.ip_address(address)
            except ValueError:
                raise ConfigError(
                    f"{key}_allowed_hosts[{i}]: {address!r} is not an IP address"
                ) from None
        if getattr(hosts, f"{prefix}_enabled") and not allowed:
            raise ConfigError(
                f"{key}_allowed_hosts: empty while {prefix}_enabled is true: list the hosts "
                "whose packets are read"
            )
        name = getattr(hosts, f"{prefix}_name")
        if CLIENT_NAME.fullmatch(name) is None:
            raise ConfigError(
                f"{key}_name: {name!r} is not a client name: use 1-64 of A-Z a-z 0-9 _ -"
            )
    if hosts.moog_name == hosts.telemetry_name:
        raise ConfigError(
            f"{where}hosts: moog_name and telemetry_name are both {hosts.moog_name!r}: "
            "two adapters with one name look like one client"
        )


def config_from_mapping(raw: Any, where: str = "") -> Config:
    """A validated Config from a parsed YAML document (``where`` prefixes messages)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(
            f"{where}the document must be a mapping of sections, got {type(raw).__name__}"
        )
    sections = _fields(Config)
    values: dict[str, Any] = {}
    for key, section in raw.items():
        if key not in sections:
            raise ConfigError(f"{where}{key}: unknown section{_suggest(str(key), list(sections))}")
        section_class = sections[key].default_factory  # each section field defaults to its class
        values[key] = _section(f"{where}{key}", section_class, section)  # type: ignore[arg-type]
    config = Config(**values)
    _cross_checks(config, where)
    return config


def load_config(path: str | Path | None = None) -> Config:
    """The config in ``path`` (YAML), or the built-in defaults (the thesis simulator) for None."""
    if path is None:
        return Config()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        raw = parse_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{at}: {problem}") from None
    return config_from_mapping(raw, where=f"{path}: ")


def config_to_mapping(config: Config) -> dict[str, Any]:
    """The effective config as plain SI values (arrays as lists), for ``config show``."""
    out: dict[str, Any] = {}
    for section in dataclasses.fields(config):
        body = getattr(config, section.name)
        entry: dict[str, Any] = {}
        for f in dataclasses.fields(body):
            value = getattr(body, f.name)
            entry[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        out[section.name] = entry
    return out
