"""What the driver and the workers do to files: digests, atomic writes, the bundle that
carries the binary, pack and scene through Ray's object store, and the output folder's
manifest of verified frames."""

import hashlib
import io
import json
import os
import tarfile
import tempfile
import tomllib
from pathlib import Path

MANIFEST = "rainbake-farm.json"
MANIFEST_FORMAT = "rainbake-farm-frames"


def sha256_bytes(data):
    return hashlib.sha256(data).hexdigest()


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_atomic(path, data):
    """Writes `data` to `path` through a temporary sibling, fsync and rename: a reader (or
    a rerun after a crash) sees the old file or the new one, never a truncated one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.farm-tmp-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def scene_inputs(scene, plate=None):
    """Every file or folder a scene reads (relative paths are the scene folder's), and the
    plate given on the command line."""
    scene = Path(scene).resolve()
    data = tomllib.loads(scene.read_text())
    found = []

    def add(table, key):
        v = table.get(key) if isinstance(table, dict) else None
        if isinstance(v, str) and not (table is data.get("lighting") and v == "pack"):
            found.append((scene.parent / v).resolve())

    add(data.get("plate", {}), "frames")
    add(data.get("depth", {}), "image")
    add(data.get("depth", {}), "folder")
    add(data.get("lighting", {}), "env")
    effects = data.get("effects", {})
    add(effects.get("splatter", {}), "mattes")
    add(effects.get("darken", {}), "reference")
    if plate is not None:
        found.append(Path(plate).resolve())
    return [p for p in found if p.exists()]


def make_bundle(binary, members):
    """A tar (in memory) of the binary as `bin/rainbake` and of `members` (name in the
    bundle → path here), and its digest, which names the workers' unpacked copy."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(binary, arcname="bin/rainbake")
        for name, path in sorted(members.items()):
            tar.add(path, arcname=name)
    data = buf.getvalue()
    return data, sha256_bytes(data)


def unpack_bundle(data, digest):
    """The bundle unpacked once per worker machine (a folder named by its digest, put in
    place by one rename, so concurrent tasks on one machine share it)."""
    root = Path(tempfile.gettempdir()) / f"rainbake-farm-{digest[:16]}"
    if root.is_dir():
        return root
    tmp = Path(tempfile.mkdtemp(prefix=root.name + ".tmp-", dir=root.parent))
    with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
        tar.extractall(tmp, filter="tar")
    try:
        os.rename(tmp, root)
    except OSError:  # another task got there first
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    return root


def common_root(paths):
    return Path(os.path.commonpath([str(p) for p in paths]))


class FrameManifest:
    """`rainbake-farm.json` in the output folder: the job's key, and the SHA-256 and size of
    every frame the driver verified. Written atomically by the driver alone."""

    def __init__(self, out, job):
        self.path = Path(out) / MANIFEST
        self.job = job
        self.frames = {}
        self.reset = False
        if self.path.exists():
            try:
                old = json.loads(self.path.read_text())
            except ValueError:
                old = {}
            if old.get("format") == MANIFEST_FORMAT and old.get("job") == job:
                self.frames = dict(old.get("frames", {}))
            elif old:
                self.reset = True

    def verified(self, name):
        """Whether frame `name` is on disk with the digest recorded for it."""
        entry = self.frames.get(name)
        path = self.path.parent / name
        if entry is None or not path.is_file():
            return False
        return path.stat().st_size == entry["bytes"] and sha256_file(path) == entry["sha256"]

    def record(self, name, digest, size):
        self.frames[name] = {"sha256": digest, "bytes": size}

    def save(self):
        body = {"format": MANIFEST_FORMAT, "version": 1, "job": self.job, "frames": self.frames}
        write_atomic(self.path, json.dumps(body, indent=1, sort_keys=True).encode())
