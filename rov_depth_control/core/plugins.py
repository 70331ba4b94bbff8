"""
Estimators and laws of other packages, found by entry point (docs/plugins.md).

A distribution registers an estimator class under the entry-point group
``rov_depth_control.estimators`` and a law class under
``rov_depth_control.laws``; the entry point's name is the name a user gives
(``estimator:=NAME``, ``law:=NAME``, ``--controllers NAME``). The groups are
read once per process, on first use (:func:`registry`), not at import: a
command that needs no parameter table pays nothing for them.

A plugin that cannot be used (its module does not import, its name is a
built-in one or another plugin's, its class or its parameters are malformed)
is left out, and its reason, one line naming it and its distribution, is
what a user gets who asks for its name (and a warning when the groups are
read). A plugin declares its own parameters with :class:`Parameter`; they
join the scenario's table (:data:`.params.SPECS`), with the plugin's default
as their default, so params files, ``rov-depth`` and the nodes check them as
they check the built-in ones.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
import importlib
import importlib.metadata
import keyword
from typing import Any, Dict, Iterator, List, Mapping, NamedTuple, Optional, Tuple
import warnings

from . import params
from .estimator_base import Estimator

ESTIMATOR_GROUP = 'rov_depth_control.estimators'
LAW_GROUP = 'rov_depth_control.laws'
_TYPES = ('float', 'int', 'str', 'float_array')


class PluginError(params.ParameterError):
    """A plugin that cannot be loaded or that failed; the message is one line naming it."""


class PluginFailure(PluginError):
    """A plugin raised while it flew (not bad input: ``rov-depth`` exits 1)."""


class PluginWarning(UserWarning):
    """An installed plugin left out (the message says which, from where and why)."""


class Parameter(NamedTuple):
    """
    A parameter a plugin adds to the scenario: its name, type, default, meaning and range.

    ``type`` is ``'float'``, ``'int'``, ``'str'`` (with ``choices``) or
    ``'float_array'``; ``low``/``high`` bound a number (``low_open``: the
    bound itself is refused). The description ends with the unit in brackets,
    as the built-in ones do.
    """

    name: str
    type: str  # noqa: A003 (the declaration's field, as params.ParamSpec's)
    default: Any
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    choices: Optional[Tuple[str, ...]] = None


@dataclass(frozen=True)
class Plugin:
    """One usable plugin: what it is, its name, where it comes from, its class."""

    what: str  # 'estimator' or 'law'
    name: str
    distribution: str  # 'name version' of the distribution that registered it
    cls: Any
    new_parameters: Tuple[str, ...]

    @property
    def label(self) -> str:
        """Return "estimator plugin 'NAME' (distribution D 1.0)", for messages."""
        return f"{self.what} plugin '{self.name}' ({self.distribution})"


@dataclass
class Registry:
    """The installed plugins, the parameter table with theirs, and the ones left out."""

    estimators: Dict[str, Plugin] = field(default_factory=dict)
    laws: Dict[str, Plugin] = field(default_factory=dict)
    problems: Dict[Tuple[str, str], str] = field(default_factory=dict)  # (what, name): why
    specs: Mapping[str, params.ParamSpec] = field(default_factory=dict, repr=False)
    defaults: Dict[str, Any] = field(default_factory=dict)

    def plugin(self, name: str) -> Optional[Plugin]:
        """Return the estimator or law plugin named ``name``, or None."""
        return self.estimators.get(name) or self.laws.get(name)

    def problem(self, what: str, name: str) -> Optional[str]:
        """Return why the ``what`` plugin ``name`` was left out, or None."""
        return self.problems.get((what, name))


_registry: Optional[Registry] = None


def registry() -> Registry:
    """Return the installed plugins, read from the entry points on the first call."""
    global _registry
    if _registry is None:
        _registry = _discover()
        for why in _registry.problems.values():
            warnings.warn(why, PluginWarning, stacklevel=2)
    return _registry


def refresh() -> Registry:
    """Read the entry points again (after a plugin was installed or sys.path changed)."""
    global _registry
    _registry = None
    importlib.invalidate_caches()  # the path finders' listings of the directories
    return registry()


def _distribution(ep) -> str:
    dist = getattr(ep, 'dist', None)
    if dist is None:
        return 'an unknown distribution'
    return f"distribution {dist.metadata['Name'] or dist.name} {dist.version}"


def _entry_points(every, group: str) -> List[Any]:
    """Return the group's entry points, each once (a path listed twice lists it twice)."""
    seen, out = set(), []
    for ep in every.select(group=group):
        key = (ep.name, ep.value, _distribution(ep))
        if key not in seen:
            seen.add(key)
            out.append(ep)
    return out


def _discover() -> Registry:
    from . import controllers, estimators, law  # here: each of them imports params
    reg = Registry()
    taken = set(estimators.ESTIMATORS) | set(law.LAWS) | set(controllers.BUILTIN_CONTROLLERS)
    every = importlib.metadata.entry_points()  # one scan of the distributions for both groups
    found = [('estimator', ep) for ep in _entry_points(every, ESTIMATOR_GROUP)]
    found += [('law', ep) for ep in _entry_points(every, LAW_GROUP)]
    by_name: Dict[str, List[Tuple[str, Any]]] = {}
    for what, ep in found:
        by_name.setdefault(ep.name, []).append((what, ep))
    specs = dict(params.BUILTIN_SPECS)
    for name, eps in by_name.items():
        for what, ep in eps:
            label = f"{what} plugin '{name}' ({_distribution(ep)})"
            if name in taken:
                reg.problems[what, name] = f'{label} is refused: {name} is a built-in name'
            elif len(eps) > 1:
                others = ', '.join(_distribution(e) for w, e in eps if e is not ep)
                reg.problems[what, name] = f'{label} is refused: {others} registers {name} too'
            else:
                try:
                    plugin, own = _load(what, name, ep, label, specs)
                except PluginError as exc:
                    reg.problems[what, name] = str(exc)
                    continue
                for spec, default in own:
                    specs[spec.name] = spec
                    reg.defaults[spec.name] = default
                (reg.estimators if what == 'estimator' else reg.laws)[name] = plugin
    if reg.estimators or reg.laws:
        for key, names in (('estimator', reg.estimators), ('law', reg.laws)):
            spec = specs[key]
            specs[key] = params.ParamSpec(spec.name, spec.type, spec.description,
                                          choices=spec.choices + tuple(names))
        reg.specs = specs
    else:
        reg.specs = params.BUILTIN_SPECS
    return reg


def _load(what: str, name: str, ep, label: str, specs: Dict[str, params.ParamSpec]):
    """Return (Plugin, [(ParamSpec, default)]) of one entry point, or raise PluginError."""
    try:
        cls = ep.load()
    except Exception as exc:  # whatever the user's module raises on import
        raise PluginError(f"{label} cannot be loaded from '{ep.value}': "
                          f'{one_line(exc)}') from None
    if what == 'estimator':
        if not (isinstance(cls, type) and issubclass(cls, Estimator)):
            raise PluginError(f"{label}: '{ep.value}' is not a subclass of "
                              'rov_depth_control.core.estimator_base.Estimator')
        own_name = getattr(cls, 'kind', None)
        reads = [n for c in reversed(cls.__mro__) for n in vars(c).get('OWN_PARAMETERS', ())]
    else:
        if not (isinstance(cls, type) and callable(getattr(cls, 'control', None))
                and callable(getattr(cls, 'reset', None))):
            raise PluginError(f"{label}: '{ep.value}' is not a class with control() and "
                              'reset() (docs/plugins.md)')
        own_name = getattr(cls, 'name', None)
        reads = list(getattr(cls, 'PARAMETERS', ()))
    attribute = 'kind' if what == 'estimator' else 'name'
    if own_name != name:
        raise PluginError(f"{label}: its class's {attribute} is {own_name!r}, not '{name}'")
    own = [_spec(label, p, specs) for p in getattr(cls, 'NEW_PARAMETERS', ())]
    new = {spec.name for spec, _ in own}
    unknown = [n for n in reads if n not in specs and n not in new]
    if unknown:
        raise PluginError(f"{label} reads '{unknown[0]}', which is neither a scenario "
                          'parameter nor one of its NEW_PARAMETERS')
    return Plugin(what, name, _distribution(ep), cls, tuple(spec.name for spec, _ in own)), own


def _spec(label: str, p, specs: Mapping[str, params.ParamSpec]):
    """Return (ParamSpec, default) of a plugin's :class:`Parameter`, or raise PluginError."""
    if not isinstance(p, Parameter):
        raise PluginError(f'{label}: NEW_PARAMETERS holds {p!r}, not a plugins.Parameter')
    where = f"{label}: parameter '{p.name}'"
    if not isinstance(p.name, str) or not p.name.isidentifier() or keyword.iskeyword(p.name):
        raise PluginError(f'{where} is not a valid parameter name')
    if p.name in specs:
        raise PluginError(f'{where} is declared already (a scenario parameter or another '
                          "plugin's)")
    if p.type not in _TYPES:
        raise PluginError(f"{where}: type {p.type!r} is not one of {', '.join(_TYPES)}")
    if p.type == 'str' and not p.choices:
        raise PluginError(f'{where}: a str parameter needs its choices')
    if p.low is not None and p.high is not None and not p.low <= p.high:
        raise PluginError(f'{where}: its range [{p.low}, {p.high}] is empty')
    spec = params.ParamSpec(p.name, p.type, str(p.description), p.low, p.high, bool(p.low_open),
                            tuple(p.choices) if p.choices else None)
    try:
        default = params.check_value(spec, p.default)
    except params.ParameterError as exc:
        raise PluginError(f'{label}: its default is refused: {exc}') from None
    return spec, default


def one_line(exc: BaseException) -> str:
    """Return 'Type: the first line of its message'."""
    text = (str(exc).splitlines() or [''])[0]
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


def built(plugin: Plugin, values: Mapping[str, Any], batch=None):
    """Return ``plugin.cls(values, batch)``; what its constructor raises as one line."""
    try:
        return plugin.cls(values, batch)
    except Exception as exc:  # the user's constructor
        raise PluginError(f'{plugin.label} cannot be built: {one_line(exc)}') from None


@contextlib.contextmanager
def failures_named(controllers, where: str = '') -> Iterator[None]:
    """
    Turn an exception inside the block into one PluginFailure line, if a plugin flies.

    ``controllers`` is a controller name of :mod:`.controllers` (or a list of
    those the block flies); if none of their laws and estimators is a plugin,
    the exception passes unchanged (a built-in's failure is a bug of this
    package, and its traceback says where).
    """
    try:
        yield
    except PluginError:
        raise
    except Exception as exc:
        from .controllers import CONTROLLERS  # here: controllers imports this module lazily
        reg = registry()
        names = [controllers] if isinstance(controllers, str) else list(controllers)
        flying = [(c, reg.plugin(n)) for c in names for n in CONTROLLERS.get(c, ())
                  if reg.plugin(n) is not None]
        if not flying:
            raise
        which = '; '.join(f"controller '{c}': {p.label}" for c, p in flying)
        verb = 'failed' if len(flying) == 1 else 'one of them failed'
        raise PluginFailure(f'{which} {verb}{where}: {one_line(exc)}') from None
