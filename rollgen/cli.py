"""The ``rollgen`` command line: schema, info, generate, simulate, validate."""

from __future__ import annotations

import argparse
import json
import sys
import time

from . import __version__
from .errors import RollgenError


def _progress(enabled: bool):
    if not enabled:
        return None
    start = time.perf_counter()

    def say(msg: str) -> None:
        print(f"  [{time.perf_counter() - start:5.2f}s] {msg}", file=sys.stderr, flush=True)

    return say


def cmd_schema(args) -> int:
    from .spec.schema import SCHEMA

    print(json.dumps(SCHEMA, indent=2))
    return 0


def cmd_info(args) -> int:
    from .pipeline import assembled_state, model_for, programs_for
    from .spec.load import load_spec

    spec = load_spec(args.spec)
    t0 = time.perf_counter()
    model = model_for(spec, _progress(sys.stderr.isatty()))
    derive = time.perf_counter() - t0
    t1 = time.perf_counter()
    programs = programs_for(model)
    cse = time.perf_counter() - t1
    x0 = assembled_state(model)
    print(f"hand {spec.name}: {spec.description}")
    print(f"  spec       {spec.source} (sha256 {spec.sha256[:16]}...)")
    print(f"  sizes      NQ = {spec.nq} joints, NC = {spec.nc} contacts, NSTATE = {len(model.state)}, "
          f"NREF = 9, NPARAM = {len(model.params)}")
    print(f"  derivation {derive:.2f} s symbolic model ({len(model.graph.defs)} staged definitions), "
          f"{cse:.2f} s common-subexpression elimination")
    print("  state      " + ", ".join(f"[{k}] {s.name}" for k, s in enumerate(model.state)))
    print("  params     " + ", ".join(f"[{k}] {p.name} = {p.default:g}" for k, p in enumerate(spec.params)))
    print("  initial    " + ", ".join(f"{s.name} = {v:.6g}" for s, v in zip(model.state, x0)))
    print("  functions  (operations after CSE)")
    for name, prog in programs.items():
        ins = ", ".join(f"{a}[{len(s) if isinstance(s, list) else 1}]" for a, s, _ in prog.fn.inputs)
        outs = ", ".join(f"{a}[{m.rows * m.cols}]" for a, m, _ in prog.fn.outputs)
        print(f"    {spec.name}_{name:<20} ({ins}) -> ({outs}): {prog.ops} ops, "
              f"{len(prog.guards)} guard{'s' if len(prog.guards) != 1 else ''}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rollgen",
        description="Symbolic models and generated controllers for multifingered hands with "
        "rolling contact (Cole, Hauser & Sastry 1987).")
    p.add_argument("--version", action="version", version=f"rollgen {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("schema", help="print the JSON Schema of the spec format")
    s.set_defaults(func=cmd_schema)

    s = sub.add_parser("info", help="sizes, layout, derivation time and operation counts of a spec")
    s.add_argument("spec", help="hand spec (YAML)")
    s.set_defaults(func=cmd_info)

    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RollgenError as exc:
        print(f"rollgen: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("rollgen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
