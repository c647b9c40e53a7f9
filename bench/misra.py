"""MISRA C 2012 findings of the generated C, by rule (cppcheck's misra addon; Debian's cppcheck).
Not a test: the counts go in the README (issue 14, item 5).

    python bench/misra.py [--hands a,b] [--real double|float] [--json FILE]"""

from __future__ import annotations

import argparse
import collections
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rollgen import pipeline  # noqa: E402


def misra_counts(files: dict[str, str], name: str) -> dict[str, int]:
    with tempfile.TemporaryDirectory() as d:
        for k, v in files.items():
            (Path(d) / k).write_text(v)
        r = subprocess.run(["cppcheck", "--addon=misra", "--std=c99", "--enable=style", "-q", f"{name}.c"],
                           cwd=d, capture_output=True, text=True)
    rules = re.findall(r"misra-c2012-(\d+\.\d+)", r.stderr)
    return dict(sorted(collections.Counter(rules).items(), key=lambda kv: [int(x) for x in kv[0].split(".")]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hands", default="two_finger_ellipse,three_finger_rail")
    ap.add_argument("--real", default="double")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if not shutil.which("cppcheck"):
        print("cppcheck is not installed (apt-get install cppcheck)", file=sys.stderr)
        return 2
    out = {}
    for name in args.hands.split(","):
        model = pipeline.model_for(str(ROOT / "specs" / f"{name}.yaml"))
        out[name] = misra_counts(pipeline.c_files(model, args.real), name)
        print(name, args.real, out[name], "total", sum(out[name].values()), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
