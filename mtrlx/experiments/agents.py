"""Agent specs: an agent's registry name plus fixed options, e.g. ``mtrl0 [posterior=likelihood]``.

A spec names one evaluated row. Its options are the ones given explicitly, with values equal to
the agent's own default dropped (``mtrl0 [samples=10]`` *is* ``mtrl0``), sorted by name, so that one
run has one name. ``label`` is the file-system-safe form used in episode file names
(``<world>__mtrl0[posterior=likelihood]__seed0.csv``); a label that would be long or hold other
characters becomes ``mtrl0[h<8 hex>]``, a hash of the options. The options are also written to the
episode CSV's columns (every agent option is), so the file name is never the only record.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from mtrlx.errors import MtrlxError

_SAFE = re.compile(r"^[A-Za-z0-9._=,+-]*$")
_MAX_LABEL = 80


def format_value(v: Any) -> str:
    """The canonical text of an option value: ``true``, ``3``, ``0.03``, ``likelihood``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def parse_value(text: str) -> Any:
    """``"0.3"`` -> 0.3, ``"true"`` -> True, ``"3"`` -> 3, anything else stays a string."""
    from mtrlx.evaluate.runner import parse_options

    return parse_options([f"v={text}"])["v"]


@dataclass(frozen=True)
class AgentSpec:
    """One agent row: registry ``name`` and its explicit ``options`` (sorted ``(key, value)`` pairs).

    ``swept`` names the options this row varies within its experiment (the axes of the ablation
    figures); it is not part of the row's identity.
    """

    name: str
    options: tuple[tuple[str, Any], ...] = ()
    swept: tuple[str, ...] = ()

    @classmethod
    def make(cls, name: str, options: Mapping[str, Any] | None = None, swept: tuple[str, ...] = ()) -> AgentSpec:
        return cls(name.strip(), tuple(sorted(dict(options or {}).items())), tuple(swept))

    @classmethod
    def parse(cls, text: str) -> AgentSpec:
        """``"mtrl0"``, ``"mtrl0 [posterior=likelihood]"`` or ``"mtrl0[posterior=likelihood,samples=3]"``."""
        s = text.strip()
        if "[" not in s:
            if not s or "]" in s or "=" in s:
                raise MtrlxError(f"bad agent spec {text!r} (expected NAME or NAME [KEY=VALUE,...])")
            return cls.make(s)
        name, _, rest = s.partition("[")
        if not rest.endswith("]") or not name.strip():
            raise MtrlxError(f"bad agent spec {text!r} (expected NAME [KEY=VALUE,...])")
        opts: dict[str, Any] = {}
        body = rest[:-1].strip()
        for item in filter(None, (p.strip() for p in body.split(","))):
            key, sep, value = item.partition("=")
            if not sep or not key.strip():
                raise MtrlxError(f"bad agent spec {text!r}: {item!r} is not KEY=VALUE")
            if key.strip() in opts:
                raise MtrlxError(f"bad agent spec {text!r}: option {key.strip()!r} given twice")
            opts[key.strip()] = parse_value(value.strip())
        return cls.make(name, opts)

    @property
    def opts(self) -> dict[str, Any]:
        return dict(self.options)

    def _body(self) -> str:
        return ",".join(f"{k}={format_value(v)}" for k, v in self.options)

    @property
    def display(self) -> str:
        """``mtrl0 [posterior=likelihood, samples=3]`` (as the report's tables print it)."""
        body = ", ".join(f"{k}={format_value(v)}" for k, v in self.options)
        return f"{self.name} [{body}]" if self.options else self.name

    @property
    def label(self) -> str:
        """File-system-safe and stable: ``mtrl0[posterior=likelihood]`` or ``mtrl0[h1a2b3c4d]``."""
        if not self.options:
            return self.name
        body = self._body()
        if _SAFE.match(body) and len(body) <= _MAX_LABEL:
            return f"{self.name}[{body}]"
        digest = hashlib.sha256(json.dumps(self.options, default=str).encode()).hexdigest()[:8]
        return f"{self.name}[h{digest}]"

    def identity(self) -> tuple[str, tuple[tuple[str, Any], ...]]:
        return (self.name, self.options)


def split_specs(text: str) -> list[str]:
    """``"strl,mtrl0[posterior=likelihood,samples=3]"`` -> ``["strl", "mtrl0[posterior=...,samples=3]"]``
    (commas inside brackets belong to the spec)."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        depth += ch == "["
        depth -= ch == "]"
        cur += ch
    out.append(cur)
    return [s.strip() for s in out if s.strip()]


def agent_class(name: str) -> Any:
    """The registry's class or factory for ``name`` (an unknown name lists the known ones)."""
    from mtrlx.registry import agents

    return agents.get(name)


def resolve(spec: AgentSpec, epsilon: float | None = None) -> AgentSpec:
    """Check ``spec`` against its agent (unknown agent or option, bad value: ``MtrlxError``), apply a
    shared ``epsilon`` where the agent has one and its spec does not set it, drop default values."""
    from mtrlx.errors import check_requires

    cls = agent_class(spec.name)
    check_requires(cls, f"agent {spec.name}")  # a missing extra is one line before any work
    defaults = getattr(cls, "defaults", None)
    opts = spec.opts
    if epsilon is not None and isinstance(defaults, dict) and "epsilon" in defaults:
        opts.setdefault("epsilon", epsilon)
    check = getattr(cls, "_check_options", None)
    if callable(check):
        checked = check(opts)  # raises MtrlxError naming the agent's options
        opts = {k: checked[k] for k in opts}
    if isinstance(defaults, dict):
        opts = {k: v for k, v in opts.items() if not (k in defaults and _same(defaults[k], v))}
    return AgentSpec.make(spec.name, opts, spec.swept)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or (isinstance(a, bool) and isinstance(b, bool) and a == b)
    return bool(a == b)


__all__ = ["AgentSpec", "agent_class", "format_value", "parse_value", "resolve", "split_specs"]
