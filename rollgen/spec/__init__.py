"""Spec stage of the pipeline: load a YAML hand spec, validate it, parse its expressions safely."""

from .load import HandSpec, load_spec, load_spec_text
from .schema import SCHEMA

__all__ = ["HandSpec", "load_spec", "load_spec_text", "SCHEMA"]
