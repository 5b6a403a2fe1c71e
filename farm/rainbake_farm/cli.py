"""The driver: `python -m rainbake_farm render|extract …` (see docs/farm.md).

Exit codes, as the binary's: 0 success; 2 bad input (the binary said so, or a range or
window that cannot be made), 1 anything else (a task that still failed after its
retries, no Ray)."""

import argparse
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from . import files, tasks
from .progress import Bar

FRAME_EXTENSIONS = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr"}


class Refused(Exception):
    """Bad input: exit 2."""


class Failed(Exception):
    """Anything else: exit 1."""


def parse_range(text):
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    if not m:
        raise argparse.ArgumentTypeError(f"'{text}' is not a frame range A-B")
    a, b = int(m[1]), int(m[2] if m[2] is not None else m[1])
    if a > b:
        raise argparse.ArgumentTypeError(f"'{text}': the first frame is after the last")
    return a, b


def find_binary(given):
    path = given or shutil.which("rainbake")
    if not path or not os.access(path, os.X_OK):
        raise Refused(
            "no rainbake binary: give --rainbake PATH, or put it on PATH (cargo install --path .)"
        )
    return str(Path(path).resolve())


def connect(args, needs_gpu):
    """Ray, on the cluster asked for: `--address` (or RAY_ADDRESS) joins a running one,
    `local` (the default without either) starts one for this run only."""
    try:
        import ray
    except ImportError:
        raise Failed("the farm needs Ray: pip install -r scripts/ci/requirements.txt (or pip install ray)")
    address = args.address or os.environ.get("RAY_ADDRESS") or "local"
    pkg = str(Path(__file__).resolve().parent)
    opts = dict(runtime_env={"py_modules": [pkg]}, log_to_driver=False, include_dashboard=False)
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
    if address == "local":
        ray.init(num_cpus=args.num_cpus, num_gpus=1 if needs_gpu else None, **opts)
    else:
        ray.init(address=address, **opts)
    return ray


def run_tasks(ray, fn, bundle, specs, resources, retries, on_result, bar):
    """Runs one task per spec, retrying a task whose worker died (or whose binary failed
    with exit 1) up to `retries` times; a task the binary refused (exit 2) stops the job.
    Returns the number of retries."""
    remote = ray.remote(fn).options(max_retries=0, **resources)
    ref = ray.put(bundle) if bundle is not None else None
    pending = {remote.remote(ref, s): (i, 0) for i, s in enumerate(specs)}
    retried = 0
    while pending:
        [done], _ = ray.wait(list(pending), num_returns=1)
        i, attempt = pending.pop(done)
        try:
            result = ray.get(done)
            why = None if "error" not in result else f"exit {result['error']}: {result['stderr']}"
            if result.get("error") == 2:
                for r in pending:
                    ray.cancel(r, force=True)
                raise Refused(result["stderr"].removeprefix("error: "))
        except ray.exceptions.RayError as e:
            why = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        if why is not None:
            if attempt >= retries:
                raise Failed(f"task {i} failed {attempt + 1} times; last: {why}")
            retried += 1
            bar.note(f"task {i} retried ({why})")
            pending[remote.remote(ref, specs[i])] = (i, attempt + 1)
            continue
        on_result(specs[i], result)
        bar.advance(retried)
    return retried


def digest_tree(h, path, name):
    """Feeds a file, or every file of a folder in order, with its name into `h`."""
    path = Path(path)
    items = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in items:
        h.update(f"{name}/{p.relative_to(path) if path.is_dir() else ''}\0".encode())
        h.update(files.sha256_file(p).encode())


def render(args):
    binary = find_binary(args.rainbake)
    first, last = args.frames
    out = Path(args.out)
    base = [binary, "render", args.pack, "--scene", args.scene, "--out", str(out)]
    plate = ["--plate", args.plate] if args.plate else []
    # The binary checks the pack, the scene and the output before any task starts.
    p = subprocess.run(base + plate + ["--plan"], capture_output=True, text=True)
    if p.returncode != 0:
        err = p.stderr.strip().removeprefix("error: ")
        raise (Refused if p.returncode == 2 else Failed)(err)
    inputs = files.scene_inputs(args.scene, args.plate)
    h = hashlib.sha256(f"{args.device} {args.format}\0".encode())
    for name, path in [("bin", binary), ("pack", args.pack), ("scene", args.scene)]:
        digest_tree(h, path, name)
    for i, path in enumerate(inputs):
        digest_tree(h, path, f"input{i}")
    job = h.hexdigest()
    out.mkdir(parents=True, exist_ok=True)
    manifest = files.FrameManifest(out, job)
    if manifest.reset:
        print(f"note: {out / files.MANIFEST} is another job's: every frame is rendered again", file=sys.stderr)
    ext = args.format
    todo = [t for t in range(first, last + 1) if not manifest.verified(f"frame_{t:05}.{ext}")]
    skipped = (last - first + 1) - len(todo)
    chunks = []
    for t in todo:  # runs of consecutive frames, at most --chunk long
        if chunks and chunks[-1][1] == t - 1 and t - chunks[-1][0] < args.chunk:
            chunks[-1][1] = t
        else:
            chunks.append([t, t])
    spec = {"device": args.device, "format": ext, "cpus": args.cpus_per_task, "out": str(out.resolve())}
    bundle = None
    if args.transfer == "store":
        root = files.common_root([Path(args.pack).resolve(), Path(args.scene).resolve(), *inputs])
        rel = lambda p: str(Path(p).resolve().relative_to(root))
        members = {rel(p): p for p in [Path(args.pack).resolve(), Path(args.scene).resolve(), *inputs]}
        bundle, spec["bundle_digest"] = files.make_bundle(binary, {"in/" + k: v for k, v in members.items()})
        spec |= {"pack": "in/" + rel(args.pack), "scene": "in/" + rel(args.scene)}
        spec["plate"] = "in/" + rel(args.plate) if args.plate else None
    else:
        spec |= {"binary": binary, "pack": str(Path(args.pack).resolve())}
        spec |= {"scene": str(Path(args.scene).resolve())}
        spec["plate"] = str(Path(args.plate).resolve()) if args.plate else None
    specs = [dict(spec, first=a, last=b) for a, b in chunks]
    t0 = time.monotonic()
    seconds = []
    stats = {"tasks": len(specs), "retries": 0}
    t_ready = t0
    if specs:
        ray = connect(args, args.device == "gpu")
        t_ready = time.monotonic()
        resources = {"num_cpus": args.cpus_per_task, "num_gpus": 1 if args.device == "gpu" else 0}

        def done(spec, result):
            for name, digest, data in result["frames"]:
                if data is not None:
                    if files.sha256_bytes(data) != digest:
                        raise Failed(f"{name}: its bytes changed on the way from the worker")
                    files.write_atomic(out / name, data)
                elif files.sha256_file(out / name) != digest:
                    raise Failed(f"{out / name}: not the frame the task wrote")
                manifest.record(name, digest, (out / name).stat().st_size)
            manifest.save()
            seconds.append(result["seconds"])

        bar = Bar(len(specs), "tasks", quiet=args.quiet)
        try:
            stats["retries"] = run_tasks(ray, tasks.render_chunk, bundle, specs, resources, args.retries, done, bar)
        finally:
            bar.finish()
            ray.shutdown()
        shutil.rmtree(out / ".farm-staging", ignore_errors=True)
    end = time.monotonic()
    wall, startup = end - t0, t_ready - t0
    rendered = len(todo)
    rate = rendered / (wall - startup) if wall > startup else 0.0
    summary = dict(stats, frames=last - first + 1, rendered=rendered, skipped=skipped,
                   wall_s=wall, startup_s=startup, frames_per_s=rate, task_s=seconds)
    print(f"{out}: {last - first + 1} frames ({rendered} rendered, {skipped} already done and verified), "
          f"{stats['tasks']} tasks, {stats['retries']} retries, {wall:.2f} s wall "
          f"({startup:.2f} s starting Ray), {rate:.2f} frames/s")
    return summary


def clip_frames(clip):
    """The frame numbers `rainbake extract --frames` counts in: a video's from 0 (ffprobe's
    packet count), a folder's names' numbers when every name has one, else 1-based
    positions (the binary's rule, src/clip/folder.rs)."""
    clip = Path(clip)
    if clip.is_file():
        p = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-count_packets",
                            "-show_entries", "stream=nb_read_packets", "-of", "csv=p=0", str(clip)],
                           capture_output=True, text=True)
        if p.returncode != 0 or not p.stdout.strip().isdigit():
            raise Refused(f"{clip}: ffprobe cannot count its frames: {p.stderr.strip()}")
        return list(range(int(p.stdout.strip())))
    names = [p.name for p in clip.iterdir() if p.suffix.lower() in FRAME_EXTENSIONS]
    numbers = [re.findall(r"\d+", Path(n).stem) for n in names]
    if names and all(numbers):
        return sorted(int(n[-1]) for n in numbers)
    return list(range(1, len(names) + 1))


def extract(args):
    binary = find_binary(args.rainbake)
    numbers = clip_frames(args.clip)
    if args.frames:
        numbers = [n for n in numbers if args.frames[0] <= n <= args.frames[1]]
    windows = [numbers[i:i + args.window] for i in range(0, len(numbers), args.window)]
    if len(windows) > 1 and len(windows[-1]) < 4:  # a window needs 4 frames: join the last
        windows[-2] += windows.pop()
    if not windows or len(windows[0]) < 4:
        raise Refused(f"{args.clip}: {len(numbers)} frames; a window needs at least 4")
    spec = {"cpus": args.cpus_per_task, "extra": args.extract_args}
    bundle = None
    if args.transfer == "store":
        bundle, spec["bundle_digest"] = files.make_bundle(binary, {"in/clip" + Path(args.clip).suffix: args.clip})
        spec["clip"] = "in/clip" + Path(args.clip).suffix
    else:
        spec |= {"binary": binary, "clip": str(Path(args.clip).resolve())}
    keep = Path(args.windows) if args.windows else Path(tempfile.mkdtemp(prefix="rainbake-windows-"))
    keep.mkdir(parents=True, exist_ok=True)
    spec["windows"] = str(keep.resolve())
    specs = [dict(spec, index=k, range=f"{w[0]}-{w[-1]}") for k, w in enumerate(windows)]
    t0 = time.monotonic()
    ray = connect(args, False)

    def done(spec, result):
        if "tar" in result:
            with tarfile.open(fileobj=io.BytesIO(result["tar"])) as tar:
                shutil.rmtree(keep / result["pack"], ignore_errors=True)
                tar.extractall(keep, filter="tar")

    bar = Bar(len(specs), "windows", quiet=args.quiet)
    try:
        retries = run_tasks(ray, tasks.extract_window, bundle, specs, {"num_cpus": args.cpus_per_task},
                            args.retries, done, bar)
    finally:
        bar.finish()
        ray.shutdown()
    packs = [str(keep / f"w{k:04}.rainpack") for k in range(len(specs))]
    cmd = [binary, "merge", *packs, "-o", args.output]
    if args.strokes:
        cmd += ["--strokes", str(args.strokes)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise (Refused if p.returncode == 2 else Failed)(p.stderr.strip().removeprefix("error: "))
    if not args.windows:
        shutil.rmtree(keep, ignore_errors=True)
    wall = time.monotonic() - t0
    print(p.stdout.strip())
    print(f"{args.output}: {len(numbers)} frames in {len(specs)} windows, {retries} retries, "
          f"{wall:.2f} s, {len(numbers) / wall:.2f} frames/s")
    return {"frames": len(numbers), "tasks": len(specs), "retries": retries, "wall_s": wall}


def parser():
    ap = argparse.ArgumentParser(prog="python -m rainbake_farm", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="verb", required=True)

    def common(p):
        p.add_argument("--address", help="a running Ray cluster (HOST:PORT or auto); default: "
                       "RAY_ADDRESS, else a local cluster started for this run")
        p.add_argument("--num-cpus", type=int, default=None,
                       help="CPUs of the local cluster (default: the machine's)")
        p.add_argument("--cpus-per-task", type=int, default=1,
                       help="CPUs each task asks Ray for and the binary's threads (default: 1)")
        p.add_argument("--transfer", choices=["store", "shared"], default="store",
                       help="store (default): the binary and inputs go to the workers through "
                       "Ray's object store; shared: every machine sees these paths")
        p.add_argument("--retries", type=int, default=3,
                       help="times a failed task is run again (default: 3)")
        p.add_argument("--rainbake", help="the rainbake binary (default: the one on PATH)")
        p.add_argument("--summary", help="also write the summary as JSON to this file (default: none)")
        p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    r = sub.add_parser("render", help="render a frame range as tasks of --chunk frames")
    r.add_argument("pack")
    r.add_argument("--scene", required=True)
    r.add_argument("--frames", type=parse_range, required=True, help="A-B, inclusive")
    r.add_argument("--out", required=True)
    r.add_argument("--chunk", type=int, default=8, help="frames per task (default: 8)")
    r.add_argument("--device", choices=["cpu", "gpu"], default="cpu",
                   help="gpu asks Ray for one GPU per task (default: cpu)")
    r.add_argument("--format", choices=["png", "exr"], default="png", help="(default: png)")
    r.add_argument("--plate", help="render over this plate instead of the scene's (default: the scene's)")
    common(r)

    e = sub.add_parser("extract", help="extract windows of a long clip as tasks, then merge them")
    e.add_argument("clip")
    e.add_argument("--window", type=int, required=True, help="frames per window (at least 4)")
    e.add_argument("-o", "--output", required=True, help="the merged pack")
    e.add_argument("--frames", type=parse_range, help="only these frame numbers (default: all)")
    e.add_argument("--strokes", type=int, help="strokes in the merged pack (default: merge's)")
    e.add_argument("--windows", help="keep the window packs in this folder (default: a temporary one)")
    e.add_argument("extract_args", nargs="*", default=[],
                   help="after --: options for every window's rainbake extract")
    common(e)
    return ap


def main(argv=None):
    args = parser().parse_args(argv)
    if getattr(args, "chunk", 1) < 1 or getattr(args, "window", 4) < 4:
        print("error: --chunk must be at least 1 and --window at least 4", file=sys.stderr)
        return 2
    try:
        summary = (render if args.verb == "render" else extract)(args)
    except Refused as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Failed as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if args.summary:
        files.write_atomic(Path(args.summary), json.dumps(summary, indent=1).encode())
    return 0
