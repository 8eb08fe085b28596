"""
Settings: config dataclass fields that carry their own description, range and liveness.

Every user-facing default lives once, in a frozen config dataclass of the part it configures
(``TSDFConfig``, ``KeyframeConfig``, ``InferenceConfig``, ...). A field declared with
:func:`setting` also says what it means, which values are valid and whether it may change while
the part runs; everything else is derived from that:

- ``validate(config)`` (called by each config's ``__post_init__``) checks ranges and choices;
- the node's ROS parameter table, its descriptors (ranges, read-only) and
  ``config/revealnet.yaml`` (``revealnet_ros.node_config``);
- CLI options, whose defaults are ``None`` = the config's default.

Ranges are inclusive, in the field's units (which its name carries: ``_m``, ``_s``, ``_hz`` ...).
"""

from dataclasses import dataclass, Field, field, fields, is_dataclass, MISSING, replace
import math
import types
import typing

SETTING_KEY = 'setting'
GROUP_KEY = 'setting_group'


@dataclass(frozen=True)
class Setting:
    """What a config field means and which values it takes."""

    description: str
    low: float | None = None  # inclusive lower bound (numbers)
    high: float | None = None  # inclusive upper bound (numbers)
    choices: tuple | None = None  # the allowed values (strings, ints)
    live: bool = False  # may change while running (else read-only once started)

    def check(self, name: str, value) -> None:
        """Raise ValueError naming ``name`` when ``value`` is out of range or not a choice."""
        if self.choices is not None:
            if value not in self.choices:
                raise ValueError(f'{name} must be one of {list(self.choices)}, got {value!r}')
            return
        if self.low is None and self.high is None:
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{name} must be a number, got {value!r}')
        if not math.isfinite(value):
            raise ValueError(f'{name} must be finite, got {value!r}')
        if (self.low is not None and value < self.low) or (
            self.high is not None and value > self.high
        ):
            raise ValueError(f'{name} must be in {self.range_text()}, got {value!r}')

    def range_text(self) -> str:
        if self.choices is not None:
            return ', '.join(map(str, self.choices))
        low = '-inf' if self.low is None else f'{self.low:g}'
        high = 'inf' if self.high is None else f'{self.high:g}'
        return f'[{low}, {high}]'


def setting(
    default,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    choices: tuple | None = None,
    live: bool = False,
) -> Field:
    """A dataclass field with its :class:`Setting` in the field's metadata."""
    meta = Setting(description, low, high, None if choices is None else tuple(choices), live)
    return field(default=default, metadata={SETTING_KEY: meta})


def settings_of(config_type) -> list[tuple[Field, Setting]]:
    """The fields of a config dataclass (class or instance) that are settings, in order."""
    if not is_dataclass(config_type):
        raise ValueError(f'{config_type!r} is not a dataclass')
    return [(f, f.metadata[SETTING_KEY]) for f in fields(config_type) if SETTING_KEY in f.metadata]


def validate(config) -> None:
    """Check every setting of ``config`` against its range / choices (raises ValueError)."""
    for f, meta in settings_of(config):
        meta.check(f.name, getattr(config, f.name))


def group(factory, prefix: str | None = None) -> Field:
    """
    A nested config field (``factory()`` is its default).

    Its settings are named ``<prefix>.<setting>``; ``prefix=None`` uses the field's name,
    ``''`` puts them at the parent's level (the names must not collide).
    """
    return field(default_factory=factory, metadata={GROUP_KEY: prefix})


@dataclass(frozen=True)
class FlatSetting:
    """One setting of a (possibly nested) config, under its dotted name."""

    name: str  # e.g. 'tsdf.voxel_size_m'
    path: tuple[str, ...]  # attribute path from the top config, e.g. ('tsdf', 'voxel_size_m')
    default: object  # '' for an optional string whose default is None
    type: type  # bool, int, float or str
    optional: bool  # a ``str | None`` field: '' stands for None
    setting: Setting


def _field_type(hint) -> tuple[type, bool]:
    """``(bool | int | float | str, optional)`` of a field's type hint."""
    optional = False
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        optional = len(args) < len(typing.get_args(hint))
        if len(args) != 1:
            raise ValueError(f'a setting must have one type, got {hint}')
        hint = args[0]
    if hint not in (bool, int, float, str):
        raise ValueError(f'a setting must be a bool, int, float or str, got {hint}')
    if optional and hint is not str:
        raise ValueError(f"only string settings may be optional (None = ''), got {hint}")
    return hint, optional


def _default(f: Field):
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    raise ValueError(f'setting {f.name} has no default')


def flat_settings(config_type, prefix: str = '', path: tuple = (), defaults=None):
    """
    Every setting of ``config_type`` and of its nested groups, in declaration order.

    Defaults are read from a default instance (``config_type()``), so a group whose factory
    sets other values than its class (e.g. fewer keyframes) reports those.
    """
    config_type = config_type if isinstance(config_type, type) else type(config_type)
    defaults = config_type() if defaults is None else defaults
    hints = typing.get_type_hints(config_type)
    out = []
    for f in fields(config_type):
        value = getattr(defaults, f.name)
        if SETTING_KEY in f.metadata:
            kind, optional = _field_type(hints[f.name])
            out.append(
                FlatSetting(
                    prefix + f.name,
                    path + (f.name,),
                    '' if value is None else value,
                    kind,
                    optional,
                    f.metadata[SETTING_KEY],
                )
            )
        elif is_dataclass(hints[f.name]):
            sub = f.metadata.get(GROUP_KEY)
            sub = f.name if sub is None else sub
            out.extend(
                flat_settings(
                    hints[f.name], prefix + (sub + '.' if sub else ''), path + (f.name,), value
                )
            )
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise ValueError(f'{config_type.__name__}: duplicate setting names in {names}')
    return out


def flat_values(config) -> dict[str, object]:
    """``{dotted name: value}`` of every setting of ``config`` (None as '' if optional)."""
    values = {}
    for s in flat_settings(config):
        value = config
        for attr in s.path:
            value = getattr(value, attr)
        values[s.name] = '' if value is None else value
    return values


def config_from_flat(config_type, values: dict):
    """
    A ``config_type`` built from ``{dotted name: value}``; names not given keep their defaults.

    Integers are accepted for float settings (YAML ``1`` for ``1.0``), ``''`` means None for
    optional strings. Unknown names, wrong types and out-of-range values raise ValueError.
    """
    by_name = {s.name: s for s in flat_settings(config_type)}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ValueError(f'unknown settings: {unknown}')
    nested: dict = {}
    for name, value in values.items():
        s = by_name[name]
        if s.type is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, s.type) or (s.type is int and isinstance(value, bool)):
            raise ValueError(f'{name} must be a {s.type.__name__}, got {value!r}')
        if s.optional and value == '':
            value = None
        node = nested
        for attr in s.path[:-1]:
            node = node.setdefault(attr, {})
        node[s.path[-1]] = value
    return _replaced(config_type(), nested)


def _replaced(config, nested: dict):
    """``config`` with the values of ``nested`` (``{attr: value or {attr: ...}}``) put in."""
    changes = {
        attr: _replaced(getattr(config, attr), value) if isinstance(value, dict) else value
        for attr, value in nested.items()
    }
    return replace(config, **changes)


def with_values(config, **given):
    """``dataclasses.replace(config, ...)`` with the values that are not None (CLI options)."""
    return replace(config, **{k: v for k, v in given.items() if v is not None})


def option_help(config_type, name: str, default=None) -> str:
    """
    Help text of a CLI option mirroring a setting: its description and the config's default.

    ``default`` overrides the shown default (e.g. where the CLI's caller picks another).
    """
    f = {f.name: f for f in fields(config_type)}[name]
    meta = f.metadata[SETTING_KEY]
    shown = _default(f) if default is None else default
    return f'{meta.description} (default: {shown})'.replace('%', '%%')
