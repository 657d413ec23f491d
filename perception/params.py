"""The base of every parameter model: each part's settings are defined once, here in the part that uses them.

The whole-house config (``supervisor.config.Config``) is built from these same models, so a default or a
bound is written in one place: the field of the part it tunes. Unknown keys, NaN and inf are refused at
every level; models are frozen, so one instance can be shared by threads and compared for change.
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, ValidationError


class Params(BaseModel):
    """A validated, frozen group of settings (pydantic): ``Model(**values)`` raises ValueError on a bad one."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def explain(err: ValidationError) -> str:
    """One line naming every bad key and why: ``a.b: Input should be greater than 0; c: ...``."""
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in err.errors())


def make_kind(registry: dict, what: str, kind: str, params: BaseModel, **context):
    """``registry[kind](params, **context)``: the one factory shape of every choice (tracker, predictor,
    policy). ``params`` is the choice's whole section (``kind`` and every kind's own settings); an unknown
    kind is a ValueError listing the known ones."""
    try:
        factory = registry[kind]
    except KeyError:
        raise ValueError(f"unknown {what} kind {kind!r}; expected one of {sorted(registry)}") from None
    return factory(params, **context)
