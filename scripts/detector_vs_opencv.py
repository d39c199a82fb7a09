"""monocatch's detector against OpenCV's HoughCircles on frames with known truth.

Reads two datasets written by `monocatch dataset` (one to tune OpenCV on, one to measure on),
runs `monocatch detect --json --time` and cv2.HoughCircles (HOUGH_GRADIENT and
HOUGH_GRADIENT_ALT) on the same PNG files, and prints per condition each tool's centre and
radius error (RMS over the frames where it found the ball), misses, false detections and mean
detection time per frame (decoding excluded for both; both on one core, each frame's fastest of
three runs, the tools alternating).

A detection is the ball when the tool's best circle lies within half the true radius of the
true centre and its radius within a quarter of the true radius; a best circle that is not the
ball is a false detection (and, on a ball frame, also a miss).
"""

import argparse
import itertools
import json
import math
import os
import pathlib
import subprocess
import time

import cv2
import numpy as np

RADIUS_MIN_PX, RADIUS_MAX_PX = 8, 40


def load(directory):
    frames = []
    for line in (directory / "truth.jsonl").read_text().splitlines():
        entry = json.loads(line)
        entry["path"] = directory / entry["file"]
        frames.append(entry)
    return frames


def is_ball(circle, frame):
    if circle is None or frame["radius_px"] is None:
        return False
    x, y, r = circle
    error = math.hypot(x - frame["centre_x_px"], y - frame["centre_y_px"])
    return error < 0.5 * frame["radius_px"] and abs(r - frame["radius_px"]) < 0.25 * frame["radius_px"]


def run_monocatch(binary, frames):
    """Best circle and detection time (s) per frame, from `monocatch detect --json --time`."""
    results = {}
    paths = [str(f["path"]) for f in frames]
    for start in range(0, len(paths), 200):
        out = subprocess.run(
            [binary, "detect", "--json", "--time", "--radius", f"{RADIUS_MIN_PX}..{RADIUS_MAX_PX}",
             "--focal-px", str(frames[0]["focal_px"])]
            + paths[start:start + 200],
            check=True, capture_output=True, text=True).stdout
        for line in out.splitlines():
            entry = json.loads(line)
            circles = entry["circles"]
            best = (circles[0]["x"], circles[0]["y"], circles[0]["r"]) if circles else None
            results[entry["image"]] = (best, entry["detect_us"] * 1e-6)
    return [results[str(f["path"])] for f in frames]


def hough(image, method, params):
    """Best circle of cv2.HoughCircles and the time it and its pre-filter took (s)."""
    start = time.perf_counter()
    source = cv2.GaussianBlur(image, (0, 0), params["blur"]) if params["blur"] > 0 else image
    circles = cv2.HoughCircles(
        source, method, dp=params["dp"], minDist=2 * RADIUS_MAX_PX,
        param1=params["param1"], param2=params["param2"],
        minRadius=RADIUS_MIN_PX, maxRadius=RADIUS_MAX_PX)
    took = time.perf_counter() - start
    best = None if circles is None else tuple(float(v) for v in circles[0][0][:3])
    return best, took


# Timed runs of every tool over the frames; each frame's fastest counts.
ROUNDS = 3

GRIDS = {
    "HOUGH_GRADIENT": (cv2.HOUGH_GRADIENT, {
        "dp": [1.0, 1.5], "param1": [60, 100, 150], "param2": [15, 20, 30, 40],
        "blur": [0, 1.5]}),
    "HOUGH_GRADIENT_ALT": (cv2.HOUGH_GRADIENT_ALT, {
        "dp": [1.0, 1.5], "param1": [50, 100, 200, 300], "param2": [0.6, 0.75, 0.85, 0.9],
        "blur": [0, 1.5]}),
}


def score(results, frames):
    """Tuning objective: fewest wrong frames (misses plus false detections), then centre error."""
    wrong, errors = 0, []
    for (best, _), frame in zip(results, frames):
        if is_ball(best, frame):
            errors.append(math.hypot(best[0] - frame["centre_x_px"], best[1] - frame["centre_y_px"]))
        elif best is not None or frame["radius_px"] is not None:
            wrong += 1
    rms = math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else math.inf
    return wrong, rms


def tune(name, frames, images):
    method, grid = GRIDS[name]
    best = None
    for values in itertools.product(*grid.values()):
        params = dict(zip(grid.keys(), values))
        results = [hough(image, method, params) for image in images]
        key = score(results, frames)
        if best is None or key < best[0]:
            best = (key, params)
    return best


def summary(results, frames):
    centre, radius, misses, false, times = [], [], 0, 0, []
    for (best, took), frame in zip(results, frames):
        times.append(took)
        if is_ball(best, frame):
            centre.append(math.hypot(best[0] - frame["centre_x_px"], best[1] - frame["centre_y_px"]))
            radius.append(best[2] - frame["radius_px"])
            continue
        if frame["radius_px"] is not None:
            misses += 1
        if best is not None:
            false += 1
    rms = lambda v: math.sqrt(sum(e * e for e in v) / len(v)) if v else float("nan")
    return rms(centre), rms(radius), misses, false, 1e3 * sum(times) / len(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--monocatch", required=True, help="the monocatch binary")
    parser.add_argument("--tuning", required=True, type=pathlib.Path, help="dataset to tune OpenCV on")
    parser.add_argument("--data", required=True, type=pathlib.Path, help="dataset to measure on")
    args = parser.parse_args()
    # One thread each, on the same core: monocatch's detector searches a frame on one thread.
    cv2.setNumThreads(1)
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})

    tuning = load(args.tuning)
    tuning_images = [cv2.imread(str(f["path"]), cv2.IMREAD_GRAYSCALE) for f in tuning]
    frames = load(args.data)
    images = [cv2.imread(str(f["path"]), cv2.IMREAD_GRAYSCALE) for f in frames]

    tuned = {}
    for name in GRIDS:
        (wrong, rms), params = tune(name, tuning, tuning_images)
        print(f"{name}: tuned on {len(tuning)} frames to {params} "
              f"({wrong} wrong frames, centre RMS {rms:.3f} px)")
        tuned[name] = params
    # On a shared machine a tool measured while a neighbour was busy looks slower: every tool
    # runs ROUNDS times, the tools alternating, and each frame keeps its fastest time.
    tools = {}
    for _ in range(ROUNDS):
        runs = {"monocatch": run_monocatch(args.monocatch, frames)}
        for name, params in tuned.items():
            runs[name] = [hough(image, GRIDS[name][0], params) for image in images]
        for name, results in runs.items():
            kept = tools.setdefault(name, results)
            tools[name] = [(best, min(took, was)) for (best, took), (_, was) in zip(results, kept)]

    conditions = list(dict.fromkeys(f["condition"] for f in frames))
    print()
    print(f"{'condition':<10} {'tool':<19} {'frames':>6} {'centre RMS px':>13} "
          f"{'radius RMS px':>13} {'misses':>6} {'false':>5} {'ms/frame':>8}")
    for condition in conditions:
        index = [i for i, f in enumerate(frames) if f["condition"] == condition]
        subset = [frames[i] for i in index]
        for name, results in tools.items():
            c, r, m, fa, ms = summary([results[i] for i in index], subset)
            print(f"{condition:<10} {name:<19} {len(subset):>6} {c:>13.3f} {r:>13.3f} "
                  f"{m:>6} {fa:>5} {ms:>8.3f}")


if __name__ == "__main__":
    main()
