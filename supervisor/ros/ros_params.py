"""The config as ROS parameters: ``--ros-args -p key:=value`` / ``--params-file`` at start, set live after.

One parameter per setting, named by its dotted path in the config model (``supervisor.resume_hold_s``,
``policy.kind``...), on the node that holds the config: the supervisor node, or the perception node under
``--only perception``. Every value goes through the one config model (SPEC 6), like a YAML key or a PATCH:

- ``config_with_overrides(cfg, node_name)`` reads the start-up overrides before anything is built (so
  ``events.path`` or ``detector.model_path`` can be set that way too); an override that does not validate,
  or an unknown key inside a config section, is a ConfigError naming the key.
- ``ConfigParameters(node, holder)`` declares the parameters with the running values and applies a live
  set through ``holder.apply_config``: refused with the model's reason, nothing changed, when it does not
  validate, when it needs a restart or weakens supervision (``supervisor.config.LIVENESS``), or always when
  ``ros.live_parameters`` is false (the default: anyone on the DDS domain can call SetParameters). A
  restart-only setting is declared ``read_only``, a numeric one carries the model's bounds in its
  descriptor (``ros2 param describe`` shows both). A change made elsewhere (PATCH /config) is copied back
  to the parameters, so ``ros2 param get`` tells the truth.

Types are dynamic on purpose: ``-p collision.threshold_m:=1`` (an integer) is a valid 1.0 m; the model,
not rclpy, decides. An unset optional setting (``detector.model_path``) or an empty list is a parameter
with no value.
"""
from __future__ import annotations

import array
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from supervisor.config import Config, ConfigError, bounds, field_of, flatten, liveness, merge, unflatten

SECTIONS = frozenset(Config.model_fields)
#: How often a change made through the REST API is copied to the parameters.
SYNC_PERIOD_S = 0.5


def _to_ros(value: Any) -> Any:
    if isinstance(value, tuple):
        value = list(value)
    return None if value == [] else value   # rclpy would type an empty list as bytes


def _from_ros(value: Any) -> Any:
    return list(value) if isinstance(value, array.array) else value


def _shows(param_value: Any, value: Any) -> bool:
    """True when a parameter holds ``value`` as the model does: ``1`` does not show ``1.0``."""
    return repr(_from_ros(param_value)) == repr(_to_ros(value))


def _is_setting(name: str) -> bool:
    return "." in name and name.split(".", 1)[0] in SECTIONS


def _patch(cfg: Config, settings: dict[str, Any]) -> dict:
    """Dotted parameter values -> a patch for ``merge``; no value on a list setting is the empty list."""
    current = flatten(cfg.model_dump())
    return unflatten({k: ([] if v is None and isinstance(current.get(k), list) else v) for k, v in settings.items()})


def descriptor(name: str) -> ParameterDescriptor:
    """``name``'s descriptor: read_only when only a restart changes it, the model's bounds when numeric."""
    meta = liveness(name)
    d = ParameterDescriptor(dynamic_typing=True, read_only=not meta.live,
                            description=("restart-only" if not meta.live else "live") + "; see config/default.yaml")
    lo, hi = bounds(name)
    if lo is not None and hi is not None:
        if field_of(name).annotation is int:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def _overrides(node_name: str, context=None) -> dict[str, Any]:
    """Every parameter given to ``node_name`` on the command line or in a params file (rclpy initialised)."""
    probe = Node(node_name, context=context, allow_undeclared_parameters=True,
                 automatically_declare_parameters_from_overrides=True, start_parameter_services=False,
                 enable_rosout=False)
    try:
        return {name: _from_ros(p.value) for name, p in probe.get_parameters_by_prefix("").items()}
    finally:
        probe.destroy_node()


def use_sim_time_given(node_name: str, *, context=None) -> bool:
    """True when ``use_sim_time`` is set for ``node_name`` at start (the node's clock then follows /clock)."""
    return _overrides(node_name, context).get("use_sim_time") is True


def config_with_overrides(cfg: Config, node_name: str, *, context=None) -> Config:
    """``cfg`` with the parameter overrides given to ``node_name`` on the command line (rclpy initialised)."""
    given = {name: v for name, v in _overrides(node_name, context).items() if _is_setting(name)}
    if not given:
        return cfg
    try:
        return merge(cfg, _patch(cfg, given))
    except ConfigError as err:
        raise ConfigError(f"ROS parameter: {err}") from None


class ConfigParameters:
    """The parameters of ``node``, kept equal to ``holder.config()`` (a SupervisorService or a LiveConfig)."""

    def __init__(self, node: Node, holder) -> None:
        self.node, self.holder = node, holder
        self._copying = False
        self._shown = holder.config()
        values = flatten(self._shown.model_dump())
        for name, value in values.items():
            # the validated value, not the override as given (``1`` for 1.0): the holder's config has the
            # overrides in it already (config_with_overrides), and a read_only parameter takes no later set
            node.declare_parameter(name, _to_ros(value), descriptor(name), ignore_override=True)
        node.add_on_set_parameters_callback(self._on_set)
        node.create_timer(SYNC_PERIOD_S, self._copy_back)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        if self._copying:
            return SetParametersResult(successful=True)
        settings = {p.name: _from_ros(p.value) for p in params if _is_setting(p.name)}
        if not settings:
            return SetParametersResult(successful=True)   # use_sim_time and the like: not ours
        cfg = self.holder.config()
        if not cfg.ros.live_parameters:
            return SetParametersResult(successful=False, reason="ros.live_parameters is false: settings are "
                                                                "read-only while running (PATCH /api/v1/config)")
        try:
            self.holder.apply_config(_patch(cfg, settings), "ROS parameter")
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self._shown = None   # stored as given: _copy_back shows it as the model holds it
        return SetParametersResult(successful=True)

    def _copy_back(self) -> None:
        """Show the running config on the parameters: a change that came another way (REST), or a value set
        as given (``1``) that the model holds as ``1.0``. The holder is not called again."""
        cfg = self.holder.config()
        if cfg is self._shown:
            return
        self._shown = cfg
        changed = []
        for k, v in flatten(cfg.model_dump()).items():
            if self.node.has_parameter(k) and not _shows(self.node.get_parameter(k).value, v):
                changed.append(Parameter(k, value=_to_ros(v)))
        if changed:   # live settings only: a restart-only (read_only) one never changes while running
            self._copying = True
            try:
                self.node.set_parameters(changed)
            finally:
                self._copying = False
