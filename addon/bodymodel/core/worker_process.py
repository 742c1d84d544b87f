"""Per-scan work in a separate Python process (bpy-free): the add-on's modal jobs run here.

Blender does not support Python threads: a thread that runs Python while Blender undoes (memfile
undo, Ctrl+Z) or evaluates the depsgraph crashes Blender (in Blender 3.4, an undo while a worker
thread ran Python crashed it in 5 runs of 5; https://docs.blender.org/api/current/info_gotchas_threading.html
recommends a process). So the work runs in a child interpreter of the same Python (the one
Blender embeds), which imports this add-on's package under the same name (a pickled Template or
result means the same class on both sides) and writes one result file per scan; the parent polls
those files from its timer, never blocking and with no thread of its own. ESC kills the child (the
scan in flight is dropped); a child that crashes becomes a failure sentence, not a crashed Blender.

    job = ProcessRun(".core.pipeline:register_for_job", common, items)   # fn(*common, name, *rest)
    job.start(); ...; job.poll_files() -> [(name, result, exception, seconds)]; job.kill()

The child: `python worker_process.py DIR` reads DIR/setup.json (package, its folder, sys.path)
and DIR/job.pkl, and writes DIR/r00000.pkl ... as each scan ends, then DIR/done.
"""
from __future__ import annotations

import importlib
import json
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
import traceback

__all__ = ["ProcessRun", "python_executable", "resolve_work", "work_one"]

_RESULT = "r{:05d}.pkl"


def _package_name() -> str:
    """This add-on's package as imported here: "bodymodel", or "bl_ext.user_default.bodymodel"."""
    return __name__.rsplit(".core.", 1)[0] if ".core." in __name__ else "bodymodel"


def resolve_work(work: str, package: str | None = None):
    """The function named by "module:function"; a module starting with "." is in the add-on's
    package (`package`, default: the name this module was imported under)."""
    module, _, func = work.partition(":")
    if module.startswith("."):
        module = (package or _package_name()) + module
    return getattr(importlib.import_module(module), func)


def work_one(work, common: tuple, item: tuple) -> tuple:
    """(name, result, exception, seconds) of work(*common, name, *rest) for item (name, *rest): the
    one step of a job, in the worker process and in Blender's own (blender -b) alike."""
    name, *rest = item
    t0 = time.perf_counter()
    try:
        return (name, work(*common, name, *rest), None, time.perf_counter() - t0)
    except Exception as exc:   # the scan's failure, reported by the main thread
        return (name, None, exc, time.perf_counter() - t0)


def python_executable() -> str:
    """The interpreter of the running Python (the one Blender embeds: its sys.executable may be a
    launcher or a shim on PATH), by its prefix first; raises RuntimeError naming what was tried."""
    v = f"{sys.version_info.major}.{sys.version_info.minor}"
    names = ("python.exe", os.path.join("bin", "python.exe")) if os.name == "nt" else \
        (os.path.join("bin", f"python{v}"), os.path.join("bin", "python3"))
    tried = []
    for root in dict.fromkeys((sys.prefix, sys.exec_prefix)):
        for name in names:
            path = os.path.join(root, name)
            tried.append(path)
            if os.path.isfile(path) and os.access(path, os.X_OK):
                return path
    if sys.executable and os.path.basename(sys.executable).lower().startswith("python"):
        return sys.executable
    raise RuntimeError(f"no Python {v} interpreter was found to run the job in (tried {', '.join(tried)} "
                       f"and sys.executable '{sys.executable}')")


def _aliases(package: str) -> dict:
    """{other name: module name} of this package's modules also imported under another name (a
    test harness's "bodymodel" for "bl_ext.user_default.bodymodel"): pickles may name either. Only
    the package and its core: the child never imports the Blender layer (it needs bpy)."""
    out = {}
    for key, mod in list(sys.modules.items()):
        name = getattr(mod, "__name__", None)
        if isinstance(name, str) and key != name and (name == package or name.startswith(package + ".core")):
            out[key] = name
    return out


def _native_module(package: str) -> list | None:
    """[module name, file] of the native module this process loaded (core/native.py), so the worker
    loads that same file and not another one its sys.path might find first."""
    native = sys.modules.get(package + ".core.native")
    mod = getattr(native, "lib", None)
    path = getattr(mod, "__file__", None)
    return [mod.__name__, path] if path else None


class ProcessRun:
    """One job's child process and its folder of result files (see the module docstring)."""

    def __init__(self, work: str, common: tuple, items: list):
        self.work, self.common, self.items = work, tuple(common), list(items)
        self.dir: str | None = None
        self.proc: subprocess.Popen | None = None
        self.read = 0          # result files taken so far
        self.exit_code: int | None = None

    def start(self) -> None:
        self.dir = tempfile.mkdtemp(prefix="bodymodel-job-")
        try:
            pkg = sys.modules[_package_name()]
            with open(os.path.join(self.dir, "setup.json"), "w", encoding="utf-8") as f:
                json.dump({"package": pkg.__name__, "aliases": _aliases(pkg.__name__),
                           "native": _native_module(pkg.__name__), "package_dir": os.path.dirname(os.path.abspath(pkg.__file__)),
                           "sys_path": [p for p in sys.path if isinstance(p, str)],
                           "python": list(sys.version_info[:2]), "parent_pid": os.getpid()}, f)
            with open(os.path.join(self.dir, "job.pkl"), "wb") as f:
                pickle.dump({"work": self.work, "common": self.common, "items": self.items}, f,
                            protocol=pickle.HIGHEST_PROTOCOL)
            flags = 0x08000000 if os.name == "nt" else 0   # CREATE_NO_WINDOW: no console flashes up
            self.proc = subprocess.Popen([python_executable(), "-s", os.path.abspath(__file__), self.dir],
                                         stdin=subprocess.DEVNULL, creationflags=flags)
        except BaseException:
            self.cleanup()
            raise

    def finished_count(self) -> int:
        """Result files written so far (ahead of those taken)."""
        n = self.read
        while self.dir is not None and os.path.exists(os.path.join(self.dir, _RESULT.format(n))):
            n += 1
        return n

    def poll_files(self, max_items: int | None = None) -> list:
        """The next result files in order, as (name, result, exception, seconds)."""
        out = []
        while self.dir is not None and (max_items is None or len(out) < max_items):
            path = os.path.join(self.dir, _RESULT.format(self.read))
            if not os.path.exists(path):
                break
            try:
                with open(path, "rb") as f:
                    item = pickle.load(f)
            except Exception as exc:   # written by this add-on's own child: a broken file is a bug
                name = self.items[self.read][0]
                item = (name, None, RuntimeError(f"its result could not be read back from the worker "
                                                 f"process ({type(exc).__name__}: {exc})"), 0.0)
            self.read += 1
            out.append(item)
        return out

    def ended(self) -> bool:
        """Whether the child has exited (its exit code in exit_code)."""
        if self.proc is None:
            return True
        if self.exit_code is None:
            self.exit_code = self.proc.poll()
        return self.exit_code is not None

    def completed(self) -> bool:
        """Whether the child wrote its end marker (every scan worked on, or it stopped on cancel)."""
        return self.dir is not None and os.path.exists(os.path.join(self.dir, "done"))

    def stop_reason(self) -> str:
        """Why the child ended before finishing: its exit (a signal is a crash) and its last error."""
        code = self.exit_code
        how = f"was killed by signal {-code} (a crash)" if code is not None and code < 0 else f"stopped (exit code {code})"
        path = os.path.join(self.dir, "error.txt") if self.dir is not None else None
        if path and os.path.exists(path):
            with open(path, encoding="utf-8", errors="replace") as f:
                last = f.read().strip().splitlines()
            if last:
                how += f" after {last[-1]}"
        return how

    def kill(self) -> None:
        if self.dir is not None:
            open(os.path.join(self.dir, "cancel"), "w").close()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()

    def wait(self, timeout=None) -> None:
        if self.proc is not None:
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                pass

    def cleanup(self) -> None:
        """Kills the child if still running and removes the folder (results not taken are lost)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.wait(5)
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None

    def __del__(self):
        try:
            self.cleanup()
        except Exception:
            pass


# ----------------------------------------------------------------------------------- the child

class _CancelFile:
    """core.jobs.run_per_scan's cancel: the parent's cancel file."""

    def __init__(self, path, parent_pid):
        self.path, self.parent_pid = path, parent_pid

    def is_set(self) -> bool:   # cancelled, or Blender has gone (quit or crashed) meanwhile
        return os.path.exists(self.path) or os.getppid() != self.parent_pid


def _import_package(name: str, folder: str):
    """Imports the add-on's package from its folder under the parent's name; the packages above it
    ("bl_ext", "bl_ext.user_default": Blender's, not importable here) become empty namespaces."""
    import importlib.util
    import types
    parts = name.split(".")
    for i in range(1, len(parts)):
        parent = ".".join(parts[:i])
        if parent not in sys.modules:
            try:
                importlib.import_module(parent)
            except ImportError:
                mod = types.ModuleType(parent)
                mod.__path__ = []
                sys.modules[parent] = mod
    spec = importlib.util.spec_from_file_location(name, os.path.join(folder, "__init__.py"),
                                                  submodule_search_locations=[folder])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _write_atomic(path: str, item) -> None:
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump(item, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def _child_main(folder: str) -> int:
    with open(os.path.join(folder, "setup.json"), encoding="utf-8") as f:
        setup = json.load(f)
    if list(sys.version_info[:2]) != setup["python"]:
        print(f"bodymodel worker: Python {sys.version_info[:2]} is not the parent's {setup['python']}",
              file=sys.stderr)
        return 3
    sys.path[:] = setup["sys_path"] + [p for p in sys.path if p not in setup["sys_path"]]
    if setup.get("native") and os.path.exists(setup["native"][1]):   # the parent's own file, under its name
        import importlib.machinery
        import importlib.util
        name, path = setup["native"]
        loader = importlib.machinery.ExtensionFileLoader(name, path)
        spec = importlib.util.spec_from_file_location(name, path, loader=loader)
        sys.modules[name] = importlib.util.module_from_spec(spec)
        loader.exec_module(sys.modules[name])
    _import_package(setup["package"], setup["package_dir"])
    for alias, name in sorted(setup.get("aliases", {}).items(), key=lambda kv: kv[0].count(".")):
        sys.modules[alias] = importlib.import_module(name)
    with open(os.path.join(folder, "job.pkl"), "rb") as f:
        job = pickle.load(f)
    work = resolve_work(job["work"], setup["package"])
    items, common = job["items"], job["common"]
    from importlib import import_module
    run_per_scan = import_module(setup["package"] + ".core.jobs").run_per_scan

    def progress(done, _n, item):
        path = os.path.join(folder, _RESULT.format(done - 1))
        try:
            _write_atomic(path, item)
        except Exception as exc:   # an exception or result that does not pickle: its sentence
            _write_atomic(path, (item[0], None, RuntimeError(f"{type(exc).__name__}: {exc}" if item[2] is None
                                                             else f"{type(item[2]).__name__}: {item[2]}"), item[3]))

    cancel = _CancelFile(os.path.join(folder, "cancel"), setup["parent_pid"])
    run_per_scan(lambda i: work_one(work, common, items[i]), len(items), progress=progress, cancel=cancel)
    open(os.path.join(folder, "done"), "w").close()
    return 0


if __name__ == "__main__":
    sys.path.pop(0)   # this file's folder (core/): its modules must not shadow top-level ones
    try:
        sys.exit(_child_main(sys.argv[1]))
    except Exception as exc:   # the parent's failure sentence quotes the last line
        traceback.print_exc()
        try:
            with open(os.path.join(sys.argv[1], "error.txt"), "w", encoding="utf-8") as f:
                f.write(f"{type(exc).__name__}: {exc}\n")
        except OSError:
            pass
        sys.exit(2)
