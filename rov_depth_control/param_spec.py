"""A parameter's spec: name, type, range, meaning (no ROS import, no numpy)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: type (``float``, ``int``, ``str``, ``float_array``), range, meaning."""

    name: str
    type: str  # noqa: A003 (the spec's public field, read as spec.type across the nodes)
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    choices: Optional[Tuple[str, ...]] = None

    def range_text(self) -> str:
        if self.choices is not None:
            return 'one of ' + ', '.join(self.choices)
        if self.low is None and self.high is None:
            return 'any finite value'
        lo = '(' if self.low_open else '['
        return f'{lo}{self.low}, {self.high}]'
