#!/usr/bin/env python3
"""The street sample for data/scene-street.toml: a real outdoor plate, the rough depth of
its road, and an overcast sky to light the rain with.

    python scripts/data/make_street_data.py FRAMES_DIR [--frame 193.png]

FRAMES_DIR holds the frames of `dataset/video.avi` of the bgslibrary repository (Andrews
Cordolino Sobral, MIT licence; a fixed traffic camera, 640x360), numbered as the video's
frames. Frame 193 has no car in it. Writes, deterministically:

- data/street/plate.png: that frame, unchanged.
- data/street/depth.png: 16-bit millimetres (depth.scale = 0.001), camera depth (distance
  along the view axis) of a flat road CAMERA_HEIGHT metres below a camera pitched
  PITCH_DEG down with a HFOV_DEG horizontal field of view, at pixel centres. Rough
  geometry chosen by eye from the lane markings' convergence; the scene file states the same
  camera, so fog, splatters and depth clipping agree with it.
- data/street/sky.hdr: the environment the drops refract, an equirectangular panorama
  (Radiance RGBE, 128x64, linear). The plate holds only road, and a drop refracts a wide
  cone of its surroundings, the sky above included, so an environment built from the plate
  alone would make the drops as grey as the road. Upper hemisphere: the CIE standard
  overcast sky, L(θ) = L_z (1 + 2 cos θ) / 3 (θ from the zenith; Moon and Spencer 1942),
  whose horizontal illuminance is E = (7/9) π L_z; lower hemisphere: a Lambertian road of
  albedo ROAD_ALBEDO under it, radiance ρ E / π = ρ (7/9) L_z. L_z is solved so that the
  road's radiance equals the plate's road (its mean linear value): the sky is then as bright
  as the exposure that made the plate says it must be.
- data/street/LICENSE.txt: the plate's licence notice.
"""

import argparse
import math
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
import linear_io  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]  # scripts/data/ -> the repository
OUT = ROOT / "data" / "street"
W, H = 640, 360
HFOV_DEG, PITCH_DEG, CAMERA_HEIGHT = 50.0, -40.0, 6.0
ROAD_ALBEDO = 0.15     # weathered asphalt and concrete: 0.1 to 0.2
FAR_M = 200.0          # the depth of a ray that misses the road (none does at this pitch)

LICENCE = """The plate data/street/plate.png is frame 193 of dataset/video.avi of the bgslibrary
repository (https://github.com/andrewssobral/bgslibrary), used under its MIT licence:

MIT License

Copyright (c) 2012-2024 Andrews Cordolino Sobral

Permission is hereby granted, free of charge, to any person obtaining a copy
of this software and associated documentation files (the "Software"), to deal
in the Software without restriction, including without limitation the rights
to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
copies of the Software, and to permit persons to whom the Software is
furnished to do so, subject to the following conditions:

The above copyright notice and this permission notice shall be included in all
copies or substantial portions of the Software.

THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
SOFTWARE.
"""


def road_depth():
    f = 0.5 * W / math.tan(math.radians(HFOV_DEG) / 2)
    # Camera frame: x right, y up, the view along −z; a pixel's ray is (x/f, y/f, −1).
    y = -(np.arange(H, dtype=np.float64)[:, None] + 0.5 - 0.5 * H) / f
    p = math.radians(PITCH_DEG)
    # The ray's world-up component after pitching the camera by p about its x axis.
    up = y * math.cos(p) + math.sin(p)
    hits = up < -1e-9
    t = np.where(hits, CAMERA_HEIGHT / np.where(hits, -up, 1.0), FAR_M)
    # t scales a ray whose view-axis component is 1, so t is the camera depth itself.
    return np.broadcast_to(np.minimum(t, FAR_M), (H, W))


def overcast_sky(road_linear):
    zenith = road_linear / (ROAD_ALBEDO * 7.0 / 9.0)
    pw, ph = 128, 64
    lat = (0.5 - (np.arange(ph) + 0.5) / ph) * math.pi          # +π/2 at the top row
    cos_zenith = np.repeat(np.sin(lat)[:, None], pw, axis=1)
    sky = zenith * (1.0 + 2.0 * np.clip(cos_zenith, 0.0, 1.0)) / 3.0
    ground = ROAD_ALBEDO * 7.0 / 9.0 * zenith
    pano = np.where(cos_zenith > 0, sky, ground)
    return np.repeat(pano[:, :, None], 3, axis=2).astype(np.float32), zenith


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("frames_dir", type=Path, metavar="FRAMES_DIR",
                    help="the frames of bgslibrary's dataset/video.avi, numbered as the video's")
    ap.add_argument("--frame", default="193.png",
                    help="the file in FRAMES_DIR that becomes the plate (default: %(default)s, "
                    "which has no car in it)")
    args = ap.parse_args()
    src = args.frames_dir / args.frame
    plate = cv2.imread(str(src))
    if plate is None or plate.shape[:2] != (H, W):
        raise SystemExit(f"{src}: not a {W}x{H} frame")
    OUT.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, OUT / "plate.png")

    depth = road_depth()
    cv2.imwrite(str(OUT / "depth.png"), np.round(depth * 1000.0).astype(np.uint16))

    # The road: the lower two thirds of the frame, away from the verge's kerb and barrier.
    road = linear_io.srgb_to_linear(plate[H // 3 : H - 20, 40 : W - 40].astype(np.float64) / 255.0)
    road_linear = float(road.mean())
    pano, zenith = overcast_sky(road_linear)
    cv2.imwrite(str(OUT / "sky.hdr"), pano[..., ::-1])
    (OUT / "LICENSE.txt").write_text(LICENCE)
    print(f"data/street: plate {args.frame}, depth {depth.min():.2f}-{depth.max():.2f} m, "
          f"road {road_linear:.4f} linear, sky zenith {zenith:.3f}")


if __name__ == "__main__":
    main()
