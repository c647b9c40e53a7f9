"""The jinja2 environment over the top-level templates/ folder (installed as rollgen.templates)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import jinja2

from ..resources import resource_dir


def template_dir() -> Path:
    return resource_dir("templates")


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(template_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
