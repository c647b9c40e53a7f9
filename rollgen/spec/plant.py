"""A plant that differs from the controller: the spec with some values changed
(``--plant-param NAME=VALUE``), for ``rollgen mjcf`` and ``simulate --plant mujoco``.

NAME is a path into the spec document, with fingers addressed by name:

    m_obj              an entry of ``parameters`` (so every value computed from it follows)
    mu                 the hand's friction coefficient
    object.mass        object.inertia, or any other field of the document
    fingers.left.mu    a field of the finger named ``left``

VALUE is a number, an expression the spec format accepts ("2*m_link"), or a relative change of
the spec's own value: "+20%" or "-20%".  The changed document is loaded and validated as any
spec, so a value the spec could not hold (a negative mass) is refused the same way.

Example: ``--plant-param mu=-20% --plant-param object.mass=+20%`` is the memo's first hand with
a fifth less friction and a fifth more object mass than its controller assumes."""

from __future__ import annotations

import math
import re

import yaml

from ..errors import SpecError
from .load import load_spec_text

_RELATIVE = re.compile(r"^\s*([+-]\s*\d+(?:\.\d*)?|[+-]\s*\.\d+)\s*%\s*$")


def _parse(item: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise SpecError("--plant-param", f"{item!r}: expected NAME=VALUE, e.g. mu=-20% or object.mass=1.2")
    return key.strip(), value.strip()


def _locate(doc: dict, key: str) -> tuple[dict, str]:
    """The mapping holding ``key``'s last part, and that part (a bare name may be a parameter)."""
    parts = key.split(".")
    if len(parts) == 1 and isinstance(doc.get("parameters"), dict) and key in doc["parameters"]:
        return doc["parameters"], key
    node = doc
    for k, part in enumerate(parts[:-1]):
        node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            raise SpecError("--plant-param", f"{key}: the spec has no '{'.'.join(parts[:k + 1])}' to change")
    return node, parts[-1]


def _resolve_path(doc: dict, key: str) -> tuple[dict, str]:
    parts = key.split(".")
    if parts[0] == "fingers":
        if len(parts) < 3:
            raise SpecError("--plant-param", f"{key}: name a field of a finger, e.g. fingers.NAME.mu")
        fingers = doc.get("fingers") or []
        finger = next((f for f in fingers if isinstance(f, dict) and f.get("name") == parts[1]), None)
        if finger is None:
            names = ", ".join(str(f.get("name")) for f in fingers if isinstance(f, dict))
            raise SpecError("--plant-param", f"{key}: no finger named '{parts[1]}' (fingers: {names})")
        return _locate(finger, ".".join(parts[2:]))
    return _locate(doc, key)


def plant_text(text: str, items: list[str]) -> tuple[str, dict]:
    """The spec text with the ``--plant-param`` items applied, and {NAME: new value text}."""
    doc = yaml.safe_load(text)
    if not isinstance(doc, dict):
        raise SpecError("", "the spec is not a mapping")
    changed: dict[str, str] = {}
    for item in items:
        key, value = _parse(item)
        node, leaf = _resolve_path(doc, key)
        rel = _RELATIVE.match(value)
        if rel:
            if leaf not in node:
                raise SpecError("--plant-param", f"{key}: the spec does not set it, so there is no value to change by "
                                                 f"{value}; give the value itself")
            factor = 1 + float(rel.group(1).replace(" ", "")) / 100
            new = f"({node[leaf]})*{factor!r}"
        else:
            try:
                number = float(value)
            except ValueError:
                new = value  # an expression: the loader parses and checks it
            else:
                if not math.isfinite(number):
                    raise SpecError("--plant-param", f"{item!r}: must be finite")
                new = number
        node[leaf] = new
        changed[key] = str(new)
    return yaml.safe_dump(doc, sort_keys=False), changed


def load_plant_spec(text: str, source: str, items: list[str]):
    """The plant's spec: the controller's spec with ``items`` applied, validated as any spec."""
    new, changed = plant_text(text, items)
    try:
        return load_spec_text(new, f"{source} (plant: {', '.join(f'{k}={v}' for k, v in changed.items())})"), changed
    except SpecError as exc:
        raise SpecError("--plant-param", f"the changed spec is not valid: {exc}") from None
