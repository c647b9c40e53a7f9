"""The JSON Schema of a rollgen hand spec (version 1), printed by ``rollgen schema``.

The schema fixes the structure (keys, types, required fields); the loader then checks what a
schema cannot express: expressions, physical signs, joint counts, an assemblable grasp."""

from __future__ import annotations

HOLD_PATTERN = "^(xi_o|xi_f|q[0-9]+)$"
SPEC_VERSION = 1

_SCALAR = {
    "description": "a number, or an expression string over numbers, pi and spec parameters "
    "(+ - * / ^ and sin cos tan exp log sqrt abs)",
    "oneOf": [{"type": "number"}, {"type": "string"}],
}
_VEC2 = {"type": "array", "items": {"$ref": "#/$defs/scalar"}, "minItems": 2, "maxItems": 2}
_IDENT = {"type": "string", "pattern": "^[A-Za-z][A-Za-z0-9_]{0,31}$"}

SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://rollgen.invalid/spec-v1.json",
    "title": "rollgen hand spec",
    "description": "A planar multifingered hand with rolling contacts (Cole, Hauser & Sastry "
    "1987). Lengths in m, masses in kg, inertias in kg m^2, angles in rad, time in s.",
    "type": "object",
    "additionalProperties": False,
    "required": ["rollgen", "name", "object", "fingers", "trajectory", "initial"],
    "properties": {
        "rollgen": {"const": SPEC_VERSION, "description": "spec format version"},
        "name": {**_IDENT, "description": "hand name; prefix of every generated C symbol"},
        "description": {"type": "string"},
        "parameters": {
            "description": "named constants usable in every expression; a value may use "
            "earlier parameters",
            "type": "object",
            "propertyNames": {"pattern": "^[A-Za-z][A-Za-z0-9_]{0,31}$"},
            "additionalProperties": {"$ref": "#/$defs/scalar"},
        },
        "runtime": {
            "description": "parameters that become runtime inputs of the generated code "
            "(after kp, kv, grasp_force, which always are)",
            "type": "array",
            "items": _IDENT,
            "uniqueItems": True,
        },
        "gravity": {**_VEC2, "description": "gravity acceleration in the base frame (default 0)"},
        "mu": {"$ref": "#/$defs/scalar", "description": "Coulomb friction coefficient"},
        "control": {
            "description": "defaults of the always-runtime parameters",
            "type": "object",
            "additionalProperties": False,
            "properties": {
                "kp": {"$ref": "#/$defs/scalar", "description": "position gain (default 25)"},
                "kv": {"$ref": "#/$defs/scalar", "description": "velocity gain (default 10)"},
                "grasp_force": {"$ref": "#/$defs/scalar", "description": "heuristic internal force scale (default 2)"},
                "mu_margin": {"$ref": "#/$defs/scalar",
                              "description": "optimal mode: friction cones tightened to mu - mu_margin (default 0.05)"},
                "f_min": {"$ref": "#/$defs/scalar",
                          "description": "optimal mode: smallest normal force per contact (default 0.1)"},
            },
        },
        "internal_force": {
            "enum": ["none", "heuristic", "optimal"],
            "description": "how the control law chooses f_N (default heuristic, the memo's Section 5)",
        },
        "object": {
            "type": "object",
            "additionalProperties": False,
            "required": ["shape", "mass", "inertia"],
            "properties": {
                "shape": {"$ref": "#/$defs/shape"},
                "mass": {"$ref": "#/$defs/scalar"},
                "inertia": {"$ref": "#/$defs/scalar", "description": "about the centre of mass"},
            },
        },
        "fingers": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/finger"}},
        "trajectory": {
            "type": "object",
            "additionalProperties": False,
            "required": ["x", "y", "theta", "duration"],
            "properties": {
                "x": {"$ref": "#/$defs/scalar"},
                "y": {"$ref": "#/$defs/scalar"},
                "theta": {"$ref": "#/$defs/scalar"},
                "duration": {"$ref": "#/$defs/scalar"},
            },
        },
        "initial": {
            "type": "object",
            "additionalProperties": False,
            "required": ["pose"],
            "properties": {
                "pose": {
                    "type": "array",
                    "items": {"$ref": "#/$defs/scalar"},
                    "minItems": 3,
                    "maxItems": 3,
                    "description": "object pose (x, y, theta) at t = 0",
                },
                "velocity": {
                    "type": "array",
                    "items": {"$ref": "#/$defs/scalar"},
                    "minItems": 3,
                    "maxItems": 3,
                    "description": "object velocity at t = 0 (default at rest)",
                },
            },
        },
    },
    "$defs": {
        "scalar": _SCALAR,
        "vec2": _VEC2,
        "shape": {
            "description": "a closed boundary curve, counter-clockwise in its body frame",
            "type": "object",
            "minProperties": 1,
            "maxProperties": 1,
            "additionalProperties": False,
            "properties": {
                "circle": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["r"],
                    "properties": {"r": {"$ref": "#/$defs/scalar"}},
                },
                "ellipse": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["a", "b"],
                    "properties": {"a": {"$ref": "#/$defs/scalar"}, "b": {"$ref": "#/$defs/scalar"}},
                },
                "curve": {
                    "description": "c(s) = (x(s), y(s)) with any regular parameter s",
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["x", "y"],
                    "properties": {
                        "x": {"type": "string"},
                        "y": {"type": "string"},
                        "parameter": {**_IDENT, "description": "default s"},
                    },
                },
            },
        },
        "pose": {
            "type": "object",
            "additionalProperties": False,
            "properties": {"position": {"$ref": "#/$defs/vec2"}, "angle": {"$ref": "#/$defs/scalar"}},
        },
        "link": {
            "type": "object",
            "additionalProperties": False,
            "required": ["mass", "inertia"],
            "properties": {
                "length": {
                    "$ref": "#/$defs/scalar",
                    "description": "offset of the next joint along the link's x axis (default 0)",
                },
                "mass": {"$ref": "#/$defs/scalar"},
                "com": {
                    "description": "centre of mass from the joint: a distance along the link, "
                    "or an [x, y] point in the link frame (default 0)",
                    "oneOf": [{"$ref": "#/$defs/scalar"}, {"$ref": "#/$defs/vec2"}],
                },
                "inertia": {"$ref": "#/$defs/scalar", "description": "about the centre of mass"},
            },
        },
        "joint": {
            "type": "object",
            "additionalProperties": False,
            "required": ["type", "link"],
            "properties": {
                "type": {"enum": ["revolute", "prismatic"]},
                "axis": {
                    **_VEC2,
                    "description": "prismatic: direction of travel in the previous frame (default [1, 0])",
                },
                "damping": {"$ref": "#/$defs/scalar", "description": "viscous joint friction"},
                "link": {"$ref": "#/$defs/link"},
            },
        },
        "finger": {
            "type": "object",
            "additionalProperties": False,
            "required": ["name", "joints", "tip", "start"],
            "properties": {
                "name": _IDENT,
                "base": {"$ref": "#/$defs/pose"},
                "joints": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/joint"}},
                "tip": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["shape"],
                    "properties": {
                        "shape": {"$ref": "#/$defs/shape"},
                        "mount": {
                            "$ref": "#/$defs/pose",
                            "description": "fingertip frame relative to the end of the last link",
                        },
                    },
                },
                "start": {
                    "description": "starting guesses for assembling the grasp; names in 'hold' "
                    "are kept exactly",
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["xi_o", "xi_f", "q"],
                    "properties": {
                        "xi_o": {"$ref": "#/$defs/scalar"},
                        "xi_f": {"$ref": "#/$defs/scalar"},
                        "q": {"type": "array", "items": {"$ref": "#/$defs/scalar"}},
                        "hold": {
                            "type": "array",
                            "uniqueItems": True,
                            "items": {"type": "string", "pattern": HOLD_PATTERN},
                        },
                    },
                },
            },
        },
    },
}
