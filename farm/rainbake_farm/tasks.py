"""What one Ray task runs on a worker: the `rainbake` binary over a frame range (render)
or a window (extract), in a private folder, returning what it made.

A task never writes the output folder's manifest: it returns each frame's SHA-256, and
the driver verifies and records it. With the object store (the default) the task returns
the bytes; with a shared path it renames each finished frame into the output folder (one
atomic rename per frame on one file system)."""

import ctypes
import os
import shutil
import signal
import subprocess
import tarfile
import tempfile
import time
from pathlib import Path

from .files import sha256_bytes, sha256_file, unpack_bundle


def _die_with_parent():
    """The rainbake child is killed with its worker (Linux: PR_SET_PDEATHSIG), so a task
    whose worker dies leaves no orphan writing beside its retry."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    except OSError:
        pass


def _paths(bundle, spec):
    """The binary and the inputs on this worker: unpacked from the bundle, or as given
    (a shared path)."""
    if bundle is None:
        return Path(spec["binary"]), lambda p: p
    root = unpack_bundle(bundle, spec["bundle_digest"])
    return root / "bin" / "rainbake", lambda p: None if p is None else str(root / p)


def _run(cmd, cpus):
    env = dict(os.environ, RAYON_NUM_THREADS=str(cpus))
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, preexec_fn=_die_with_parent)
    return p.returncode, p.stderr.strip()


def render_chunk(bundle, spec):
    """Renders frames spec["first"]..spec["last"]; returns each frame's name and digest
    (and bytes, through the object store), or the binary's exit code and message."""
    t0 = time.monotonic()
    binary, here = _paths(bundle, spec)
    shared = bundle is None
    parent = Path(spec["out"]) / ".farm-staging" if shared else None
    if parent is not None:
        parent.mkdir(exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="rainbake-task-", dir=parent))
    try:
        cmd = [str(binary), "render", here(spec["pack"]), "--scene", here(spec["scene"])]
        cmd += ["--out", str(work / "frames"), "--frames", f"{spec['first']}-{spec['last']}"]
        cmd += ["--device", spec["device"], "--format", spec["format"], "-q"]
        if spec.get("plate"):
            cmd += ["--plate", here(spec["plate"])]
        code, err = _run(cmd, spec["cpus"])
        if code != 0:
            return {"error": code, "stderr": err}
        frames = []
        for t in range(spec["first"], spec["last"] + 1):
            name = f"frame_{t:05}.{spec['format']}"
            path = work / "frames" / name
            if shared:
                digest = sha256_file(path)
                os.replace(path, Path(spec["out"]) / name)
                frames.append((name, digest, None))
            else:
                data = path.read_bytes()
                frames.append((name, sha256_bytes(data), data))
        return {"frames": frames, "seconds": time.monotonic() - t0, "pid": os.getpid()}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def extract_window(bundle, spec):
    """Extracts window spec["index"] (frames spec["range"]) into a pack; returns the pack as
    a tar (object store) or writes it under spec["windows"] (shared path)."""
    t0 = time.monotonic()
    binary, here = _paths(bundle, spec)
    work = Path(tempfile.mkdtemp(prefix="rainbake-window-"))
    try:
        name = f"w{spec['index']:04}.rainpack"
        pack = work / name
        cmd = [str(binary), "extract", here(spec["clip"]), "--frames", spec["range"]]
        cmd += ["-o", str(pack), "-q"] + list(spec["extra"])
        code, err = _run(cmd, spec["cpus"])
        if code != 0:
            return {"error": code, "stderr": err}
        if bundle is None:
            dest = Path(spec["windows"]) / name
            if dest.exists():
                shutil.rmtree(dest)
            shutil.move(str(pack), dest)
            return {"pack": name, "seconds": time.monotonic() - t0}
        tar_path = work / "pack.tar"
        with tarfile.open(tar_path, "w") as tar:
            tar.add(pack, arcname=name)
        return {"pack": name, "tar": tar_path.read_bytes(), "seconds": time.monotonic() - t0}
    finally:
        shutil.rmtree(work, ignore_errors=True)
