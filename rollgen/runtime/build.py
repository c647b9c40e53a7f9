"""Compile generated C with the system compiler and load it with ctypes.

Shared libraries are cached by the hash of their sources, flags and compiler, under
``$ROLLGEN_CACHE`` (default ``~/.cache/rollgen``); a cache entry is written atomically."""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import SingularError, ToolchainError

STRICT_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal", "-Werror"]


def find_compiler(name: str | None = None) -> str:
    """The C compiler to use: ``name``, else $CC, else cc, gcc or clang on PATH."""
    candidates = [name] if name else ([os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"])
    for c in candidates:
        path = shutil.which(c)
        if path:
            return path
    raise ToolchainError(
        f"no C compiler found (looked for {', '.join(candidates)}): install one, e.g. "
        "'apt-get install gcc', or set CC to its path")


def cache_dir() -> Path:
    root = os.environ.get("ROLLGEN_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "rollgen")
    return Path(root)


def compile_c(sources: dict[str, str], output: Path, flags: list[str], compiler: str | None = None,
              link: bool = True) -> None:
    """Compile ``sources`` ({filename: text}; headers are written too) into ``output``."""
    cc = find_compiler(compiler)
    with tempfile.TemporaryDirectory(prefix="rollgen-cc-") as tmp:
        for fname, text in sources.items():
            Path(tmp, fname).write_text(text)
        cfiles = [str(Path(tmp, f)) for f in sources if f.endswith(".c")]
        cmd = [cc, *flags, "-I", tmp, *cfiles, "-o", str(output)]
        if not link:
            cmd.insert(1, "-c")
        if link:
            cmd.append("-lm")
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise ToolchainError(f"C compilation failed ({' '.join(cmd[:1] + flags)}):\n{r.stderr.strip()}")


def build_shared(sources: dict[str, str], flags: list[str] | None = None, compiler: str | None = None) -> Path:
    """A shared library of ``sources``, from the cache when the same sources were built before."""
    flags = list(flags or ["-O2"]) + STRICT_FLAGS + ["-shared", "-fPIC"]
    cc = find_compiler(compiler)
    key = hashlib.sha256(json.dumps([sorted(sources.items()), flags, cc]).encode()).hexdigest()[:24]
    target = cache_dir() / "build" / key / "librollgen.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(f".tmp{os.getpid()}")
    compile_c(sources, tmp, flags, cc)
    os.replace(tmp, target)
    return target


def _scalar(arg: dict) -> bool:
    """A function argument passed by value (the time t, the estimate's dt), not an array."""
    return bool(arg.get("scalar")) or (arg["size"] == 1 and arg["name"] == "t")


class Diagnosis(ctypes.Structure):
    """NAME_diagnosis of the generated header."""

    _fields_ = [("status", ctypes.c_int), ("finger", ctypes.c_int), ("check", ctypes.c_char_p)]


class CFunctions:
    """The generated functions of one hand, called with numpy arrays.

    ``lib.call("control", state, ref, params)`` returns (status, [outputs...]); the output
    sizes come from model.json."""

    def __init__(self, path: Path, man: dict, real: str = "double"):
        self.path = Path(path)
        self.man = man
        self.lib = ctypes.CDLL(str(self.path))
        self.ctype = ctypes.c_double if real == "double" else ctypes.c_float
        self.dtype = np.float64 if real == "double" else np.float32
        ptr = ctypes.POINTER(self.ctype)
        self._fns = {}
        for name, f in man["functions"].items():
            cf = getattr(self.lib, f["symbol"])
            cf.restype = ctypes.c_int
            cf.argtypes = [self.ctype if _scalar(i) else ptr for i in f["inputs"]] + \
                          [ptr for _ in f["outputs"]]
            self._fns[name] = (cf, f)

    def _ptr(self, a: np.ndarray):
        return a.ctypes.data_as(ctypes.POINTER(self.ctype))

    def call(self, name: str, *inputs):
        return self._invoke(name, inputs)

    def _invoke(self, name: str, inputs, diag=None, warm=None):
        cf, f = self._fns[name]
        args, keep = [], []
        for spec, v in zip(f["inputs"], inputs):
            if _scalar(spec):
                args.append(float(v))
            elif v is None and spec.get("optional"):
                args.append(None)  # NULL
            else:
                a = np.ascontiguousarray(v, dtype=self.dtype)
                if a.size != spec["size"]:
                    raise ValueError(f"{name}: input {spec['name']} needs {spec['size']} values, got {a.size}")
                keep.append(a)
                args.append(self._ptr(a))
        outs = [np.full(o["size"], np.nan, dtype=self.dtype) for o in f["outputs"]]
        if warm is not None:  # NAME_f_warm(..., warm, NULL)
            fw = getattr(self.lib, f["symbol"] + "_warm")
            if fw.argtypes is None:
                fw.restype = ctypes.c_int
                fw.argtypes = [*cf.argtypes, ctypes.POINTER(self.ctype), ctypes.POINTER(Diagnosis)]
            status = fw(*args, *[self._ptr(o) for o in outs], self._ptr(warm), None)
        elif diag is None:
            status = cf(*args, *[self._ptr(o) for o in outs])
        else:
            fd = getattr(self.lib, f["symbol"] + "_diag")
            if fd.argtypes is None:  # declared once per library handle
                fd.restype = ctypes.c_int
                fd.argtypes = [*cf.argtypes, ctypes.POINTER(Diagnosis)]
            status = fd(*args, *[self._ptr(o) for o in outs], ctypes.byref(diag))
        return status, outs

    def call_warm(self, name: str, warm: np.ndarray, *inputs) -> tuple[int, list]:
        """(status, outputs) of NAME_f_warm: ``warm`` (NAME_NWARM values of this library's real
        type, zeros at first) is read and updated in place, as a control loop's array is."""
        if not self._fns[name][1].get("warm"):
            raise ValueError(f"{self.man['name']}_{name} has no warm-started variant")
        if warm.dtype != self.dtype or warm.size != self.man["warm_size"] or not warm.flags.c_contiguous:
            raise ValueError(f"warm must be {self.man['warm_size']} contiguous {np.dtype(self.dtype).name} values")
        return self._invoke(name, inputs, warm=warm)

    def diagnose(self, name: str, *inputs) -> tuple[int, list, str | None, str | None]:
        """(status, outputs, finger name or None, the failed check or None) by NAME_f_diag: which
        finger's check failed (``NAME_diagnosis``).  Functions without a _diag variant
        (NAME_estimate) give None, None."""
        if not hasattr(self.lib, self._fns[name][1]["symbol"] + "_diag"):
            return (*self.call(name, *inputs), None, None)
        d = Diagnosis(0, -1, None)
        status, outs = self._invoke(name, inputs, d)
        fingers = [g["name"] for g in self.man["fingers"]]
        finger = fingers[d.finger] if 0 <= d.finger < len(fingers) else None
        return status, outs, finger, d.check.decode() if d.check else None

    def __getattr__(self, name):
        fns = self.__dict__.get("_fns", {})
        if name in fns:
            def checked(*inputs):
                status, outs = self.call(name, *inputs)
                if status != 0:
                    _, _, finger, check = self.diagnose(name, *inputs)
                    where = (f" (finger '{finger}': {check})" if finger else f" ({check})") if check else ""
                    raise SingularError(f"{self.man['name']}_{name} returned status {status}: "
                                        f"{status_meaning(self.man, status)}{where}")
                return outs[0] if len(outs) == 1 else outs
            return checked
        raise AttributeError(name)


def status_meaning(man: dict, code: int) -> str:
    for k, v in man["status"].items():
        if v["code"] == code:
            return f"{k} ({v['meaning'].replace('<NAME>', man['name'].upper())})"
    return "unknown status"
