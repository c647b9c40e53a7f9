"""The JSON Schema of a rollgen hand spec (version 1), printed by ``rollgen schema``.

One format, two kinds of hand: a spec is **planar** unless its top-level ``space`` is 3 (absent
or 2: planar, unchanged), and **spatial** with ``space: 3`` (docs/interface.md §7).
``PLANAR_SCHEMA`` and ``SPATIAL_SCHEMA`` are the two kinds on their own (the loader validates a
document against the one its ``space`` selects, so every message names the field of that kind);
``SCHEMA`` covers both with ``if space == 3 then spatial else planar`` and is what ``rollgen
schema`` prints.

The schema fixes the structure (keys, types, required fields); the loader then checks what a
schema cannot express: expressions, physical signs, joint counts, an assemblable grasp."""

from __future__ import annotations

HOLD_PATTERN = "^(xi_o|xi_f|q[0-9]+)$"
SPATIAL_HOLD_PATTERN = "^(u_o|v_o|u_f|v_f|q[1-3])$"
SPEC_VERSION = 1
SPACES = (2, 3)  # the values of the top-level key `space`: 2 planar (the default), 3 spatial

_SCALAR = {
    "description": "a number, or an expression string over numbers, pi and spec parameters "
    "(+ - * / ^ and sin cos tan exp log sqrt abs)",
    "oneOf": [{"type": "number"}, {"type": "string"}],
}
_VEC2 = {"type": "array", "items": {"$ref": "#/$defs/scalar"}, "minItems": 2, "maxItems": 2}
_IDENT = {"type": "string", "pattern": "^[A-Za-z][A-Za-z0-9_]{0,31}$"}
_SPACE = {
    "enum": list(SPACES),
    "description": "2 (the default): a planar hand; 3: a spatial hand (the spatial schema applies)",
}

PLANAR_SCHEMA: dict = {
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
        "space": _SPACE,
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
                "com": {"$ref": "#/$defs/vec2",
                        "description": "where the centre of mass sits in the shape's coordinates (default "
                        "[0, 0]); the object frame, the pose X and the trajectory are the centre of mass's"},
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
                "origin": {
                    "$ref": "#/$defs/pose",
                    "description": "the joint frame at q = 0 relative to the end of the previous link "
                    "(the first joint's: the finger's base frame); default position [0, 0], angle 0",
                },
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
                "mu": {"$ref": "#/$defs/scalar",
                       "description": "this contact's friction coefficient (default: the hand's mu)"},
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
                        "mass": {"$ref": "#/$defs/scalar",
                                 "description": "the fingertip body's mass, rigid on the last link (default 0)"},
                        "com": {"$ref": "#/$defs/vec2",
                                "description": "its centre of mass in the fingertip frame (default [0, 0])"},
                        "inertia": {"$ref": "#/$defs/scalar",
                                    "description": "its inertia about that centre of mass (default 0)"},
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


# -- spatial hands (space: 3; docs/interface.md §7) -------------------------------------------

_VEC3 = {"type": "array", "items": {"$ref": "#/$defs/scalar"}, "minItems": 3, "maxItems": 3}

_SPATIAL_DEFS: dict = {
    "vec3": _VEC3,
    "frame": {
        "description": "a fixed transform (URDF origin): translation xyz, then rotation "
        "R = Rz(yaw) Ry(pitch) Rx(roll) with rpy = [roll, pitch, yaw]; both default 0",
        "type": "object",
        "additionalProperties": False,
        "properties": {"xyz": {"$ref": "#/$defs/vec3"}, "rpy": {"$ref": "#/$defs/vec3"}},
    },
    "surface": {
        "description": "a body's boundary c(u, v) in its body frame; outward normal "
        "(c_u x c_v) / |c_u x c_v|",
        "type": "object",
        "minProperties": 1,
        "maxProperties": 1,
        "additionalProperties": False,
        "properties": {
            "sphere": {
                "description": "c = r (cos u cos v, sin u cos v, sin v); poles v = +-pi/2 degenerate",
                "type": "object",
                "additionalProperties": False,
                "required": ["r"],
                "properties": {"r": {"$ref": "#/$defs/scalar"}},
            },
            "ellipsoid": {
                "description": "c = (a cos u cos v, b sin u cos v, c sin v); poles v = +-pi/2 degenerate",
                "type": "object",
                "additionalProperties": False,
                "required": ["a", "b", "c"],
                "properties": {"a": {"$ref": "#/$defs/scalar"}, "b": {"$ref": "#/$defs/scalar"},
                               "c": {"$ref": "#/$defs/scalar"}},
            },
            "surface": {
                "description": "c(u, v) = (x, y, z) with any regular parameters, ordered so that "
                "c_u x c_v points out of the body",
                "type": "object",
                "additionalProperties": False,
                "required": ["x", "y", "z"],
                "properties": {
                    "x": {"type": "string"},
                    "y": {"type": "string"},
                    "z": {"type": "string"},
                    "parameters": {"type": "array", "items": _IDENT, "minItems": 2, "maxItems": 2,
                                   "uniqueItems": True, "description": "default [u, v]"},
                },
            },
        },
    },
    "inertia": {
        "description": "inertia tensor about the centre of mass: {ixx, iyy, izz, ixy, ixz, iyz} "
        "(URDF: the tensor's entries; ixy, ixz, iyz default 0) or a symmetric 3 x 3 matrix",
        "type": ["object", "array"],
        "additionalProperties": False,
        "required": ["ixx", "iyy", "izz"],
        "properties": {k: {"$ref": "#/$defs/scalar"} for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")},
        "items": {"$ref": "#/$defs/vec3"},
        "minItems": 3,
        "maxItems": 3,
    },
    "spatial_link": {
        "type": "object",
        "additionalProperties": False,
        "required": ["mass", "inertia"],
        "properties": {
            "mass": {"$ref": "#/$defs/scalar"},
            "com": {"$ref": "#/$defs/vec3", "description": "centre of mass in the joint frame (default 0)"},
            "inertia": {"$ref": "#/$defs/inertia"},
        },
    },
    "spatial_joint": {
        "type": "object",
        "additionalProperties": False,
        "required": ["type", "axis", "link"],
        "properties": {
            "type": {"enum": ["revolute", "prismatic"]},
            "origin": {"$ref": "#/$defs/frame",
                       "description": "the joint frame in the previous link's frame (the first "
                       "joint's: in the finger's base frame) at q = 0"},
            "axis": {"$ref": "#/$defs/vec3",
                     "description": "unit vector in the joint frame: rotation about it (revolute) "
                     "or translation along it (prismatic) by q"},
            "damping": {"$ref": "#/$defs/scalar", "description": "viscous joint friction"},
            "link": {"$ref": "#/$defs/spatial_link"},
        },
    },
    "spatial_finger": {
        "type": "object",
        "additionalProperties": False,
        "required": ["name", "joints", "tip", "start"],
        "properties": {
            "name": _IDENT,
            "base": {"$ref": "#/$defs/frame", "description": "the finger's base frame in the palm frame"},
            "joints": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/spatial_joint"}},
            "tip": {
                "type": "object",
                "additionalProperties": False,
                "required": ["shape"],
                "properties": {
                    "shape": {"$ref": "#/$defs/surface"},
                    "mount": {"$ref": "#/$defs/frame",
                              "description": "fingertip frame in the last link's frame"},
                },
            },
            "start": {
                "description": "starting guesses for assembling the grasp; names in 'hold' "
                "are kept exactly",
                "type": "object",
                "additionalProperties": False,
                "required": ["xi_o", "xi_f", "q"],
                "properties": {
                    "xi_o": {"$ref": "#/$defs/vec2", "description": "(u_o, v_o) on the object"},
                    "xi_f": {"$ref": "#/$defs/vec2", "description": "(u_f, v_f) on the fingertip"},
                    "q": {"type": "array", "items": {"$ref": "#/$defs/scalar"}},
                    "hold": {
                        "type": "array",
                        "uniqueItems": True,
                        "items": {"type": "string", "pattern": SPATIAL_HOLD_PATTERN},
                    },
                },
            },
        },
    },
}

SPATIAL_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://rollgen.invalid/spec-v1.json",
    "title": "rollgen hand spec (spatial)",
    "description": "A spatial multifingered hand with rolling contacts. Lengths in m, masses in "
    "kg, inertias in kg m^2, angles in rad, time in s.",
    "type": "object",
    "additionalProperties": False,
    "required": ["rollgen", "space", "name", "object", "fingers", "trajectory", "initial"],
    "properties": {
        "rollgen": PLANAR_SCHEMA["properties"]["rollgen"],
        "space": {"const": 3, "description": "a spatial hand"},
        "name": PLANAR_SCHEMA["properties"]["name"],
        "description": {"type": "string"},
        "parameters": PLANAR_SCHEMA["properties"]["parameters"],
        "runtime": PLANAR_SCHEMA["properties"]["runtime"],
        "gravity": {**_VEC3, "description": "gravity acceleration in the base frame (default 0)"},
        "mu": PLANAR_SCHEMA["properties"]["mu"],
        "control": PLANAR_SCHEMA["properties"]["control"],
        "internal_force": PLANAR_SCHEMA["properties"]["internal_force"],
        "object": {
            "type": "object",
            "additionalProperties": False,
            "required": ["shape", "mass", "inertia"],
            "properties": {
                "shape": {"$ref": "#/$defs/surface"},
                "mass": {"$ref": "#/$defs/scalar"},
                "inertia": {"$ref": "#/$defs/inertia", "description": "about the centre of mass, object frame"},
            },
        },
        "fingers": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/spatial_finger"}},
        "trajectory": {
            "description": "desired object motion as expressions of t: position of the centre of "
            "mass and orientation R_d = Rz(yaw) Ry(pitch) Rx(roll)",
            "type": "object",
            "additionalProperties": False,
            "required": ["x", "y", "z", "roll", "pitch", "yaw", "duration"],
            "properties": {k: {"$ref": "#/$defs/scalar"}
                           for k in ("x", "y", "z", "roll", "pitch", "yaw", "duration")},
        },
        "initial": {
            "type": "object",
            "additionalProperties": False,
            "required": ["pose"],
            "properties": {
                "pose": {
                    "description": "object pose at t = 0: position of the centre of mass and the "
                    "orientation as rpy or as a unit quaternion (w, x, y, z) (default identity)",
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["position"],
                    "properties": {
                        "position": {"$ref": "#/$defs/vec3"},
                        "rpy": {"$ref": "#/$defs/vec3"},
                        "quaternion": {"type": "array", "items": {"$ref": "#/$defs/scalar"},
                                       "minItems": 4, "maxItems": 4},
                    },
                    "not": {"required": ["rpy", "quaternion"]},
                },
                "velocity": {
                    "description": "object velocity at t = 0, base frame (default at rest)",
                    "type": "object",
                    "additionalProperties": False,
                    "properties": {"v": {"$ref": "#/$defs/vec3"}, "omega": {"$ref": "#/$defs/vec3"}},
                },
            },
        },
    },
    "$defs": {"scalar": _SCALAR, "vec2": _VEC2, **_SPATIAL_DEFS},
}


def _kind(schema: dict) -> dict:
    """A kind's top-level schema without its own dialect, id and definitions (for SCHEMA)."""
    return {k: v for k, v in schema.items() if k not in ("$schema", "$id", "$defs")}


assert not set(PLANAR_SCHEMA["$defs"]) & set(_SPATIAL_DEFS)
SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://rollgen.invalid/spec-v1.json",
    "title": "rollgen hand spec",
    "description": "A multifingered hand with rolling contacts (Cole, Hauser & Sastry 1987): "
    "planar unless 'space' is 3 (then the spatial schema applies). Lengths in m, masses in kg, "
    "inertias in kg m^2, angles in rad, time in s.",
    "type": "object",
    "required": ["rollgen"],
    "properties": {"rollgen": PLANAR_SCHEMA["properties"]["rollgen"], "space": _SPACE},
    "if": {"required": ["space"], "properties": {"space": {"const": 3}}},
    "then": {"$ref": "#/$defs/spatial_hand"},
    "else": {"$ref": "#/$defs/planar_hand"},
    "$defs": {**PLANAR_SCHEMA["$defs"], **_SPATIAL_DEFS,
              "planar_hand": _kind(PLANAR_SCHEMA), "spatial_hand": _kind(SPATIAL_SCHEMA)},
}
