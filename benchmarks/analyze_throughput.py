"""Throughput of ``blendvision analyze`` and ``blendvision flow`` against bare decoding (issue 27).

What it measures (everything in a temporary folder, removed afterwards unless ``--keep``):

1. ``blendvision synth`` renders 720x480, 30 fps drum videos of ``--short-s`` (60) and
   ``--long-s`` (300) seconds as FFV1 (lossless), MJPEG and MPEG-4/XVID; H.264 (MP4, libx264,
   key frame every 30 frames) and DV (AVI, dvvideo, 4:1:1, 29.97 fps) are encoded from the FFV1
   file with Debian's ``ffmpeg`` (without it those codecs are skipped and say so).
2. For each video, ``--repeats`` alternating rounds of the bare ``cv2.VideoCapture.grab()``
   loop in this process (decoding only, FFmpeg's default threads) and one whole ``blendvision
   analyze`` process with its defaults (decoder errors read, bed mask on, garbage test on):
   wall seconds, CPU seconds (user + system, of this process for the loop, of the child for
   analyze) and the child's peak RSS, best (shortest) of the rounds.
3. Per codec, from the two lengths: the per-frame rate of analyze against bare decoding's,
   ``(grab_long - grab_short) / (analyze_long - analyze_short)``, and analyze's fixed cost,
   what is left of its short run after its per-frame cost, less the bare loop's own (the
   issue's definitions); the whole-process ratio of each file is ``grab / analyze``.
4. ``flow`` on a 60 s 720x480 drum with a flowing layer (MPEG-4): its default (sampled pairs)
   against ``analyze`` of the same file in the same run, and against ``flow --pairs all`` (the
   every-pair reference, minutes; ``--no-flow-reference`` skips it): time, drum speed, layer.

``--json FILE`` writes the rows (benchmarks/results/analyze_throughput.json is the committed run,
quoted by docs/performance.md between its ``analyze_throughput`` markers; tests/test_docs.py
checks that the page's table is this script's table of that file). The load average before and
after is printed: the figures mean little on a busy machine.

Run: ``python benchmarks/analyze_throughput.py [--codecs xvid,h264,dv] [--json FILE] [--markdown FILE]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

SYNTH_CODECS = {"ffv1": "ffv1", "mjpg": "mjpg", "xvid": "xvid"}
FFMPEG_CODECS = {
    "h264": ("drum.mp4", ["-c:v", "libx264", "-preset", "medium", "-g", "30", "-pix_fmt", "yuv420p"]),
    "dv": ("drum_dv.avi", ["-c:v", "dvvideo", "-pix_fmt", "yuv411p", "-r", "30000/1001"]),
}
CODEC_NAMES = {"ffv1": "FFV1", "mjpg": "MJPEG", "xvid": "MPEG-4 (XVID)", "h264": "H.264", "dv": "DV"}

#: Runs a command as ITS child and prints, last on stderr, that child's peak RSS, CPU seconds
#: (``wait4``) and wall time. Linux carries a process's resident high-water mark across ``exec``
#: from the address space it had at ``fork``, so a child forked straight from this (large)
#: benchmark process would report this process's RSS; forked from the small launcher it reports
#: its own.
_LAUNCHER = (
    "import os, subprocess, sys, time\n"
    "t0 = time.perf_counter()\n"
    "p = subprocess.Popen(sys.argv[1:])\n"
    "_, status, usage = os.wait4(p.pid, 0)\n"
    "print(f'maxrss_kib {usage.ru_maxrss} seconds {time.perf_counter() - t0:.6f} '\n"
    "      f'cpu {usage.ru_utime + usage.ru_stime:.6f}', file=sys.stderr)\n"
    "sys.exit(os.waitstatus_to_exitcode(status))\n"
)


def grab_loop(video: Path) -> tuple[int, float, float]:
    """Frames, wall and CPU seconds of a bare ``grab()`` loop (decode only, OpenCV's defaults)."""
    cap = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
    cpu0, t0 = _cpu_self(), time.perf_counter()
    n = 0
    while cap.grab():
        n += 1
    wall, cpu = time.perf_counter() - t0, _cpu_self() - cpu0
    cap.release()
    return n, wall, cpu


def _cpu_self() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_command(args: list[str]) -> dict:
    """Wall and CPU seconds and peak RSS (MiB) of one whole ``blendvision`` process."""
    cmd = [sys.executable, "-c", _LAUNCHER, sys.executable, "-c",
           "import sys; from blendvision.cli import main; sys.exit(main())", *args]
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    *_, last = proc.stderr.strip().splitlines() or [""]
    if proc.returncode != 0 or not last.startswith("maxrss_kib "):
        raise RuntimeError(f"{' '.join(args[:2])} exited with {proc.returncode}: {proc.stderr.strip()}")
    fields = last.split()
    return {"wall_s": float(fields[3]), "cpu_s": float(fields[5]), "rss_mib": int(fields[1]) / 1024.0}


def render(folder: Path, seconds: float, codec: str, *, flowing: bool = False) -> tuple[Path, Path] | None:
    """The video of ``codec`` and its window file (None if it cannot be made here)."""
    from blendvision.cli import main

    tag = "flowing_" if flowing else ""
    if codec in SYNTH_CODECS:
        target = folder / f"{tag}{codec}_{seconds:g}"
        if not (target / "drum.avi").exists():
            with contextlib.redirect_stdout(io.StringIO()):
                code = main(["synth", str(target), "--duration", str(seconds), "--codec", SYNTH_CODECS[codec],
                             "--frame-size", "720x480", "--fps", "30", "--rpm", "4.6",
                             *(["--flowing-layer"] if flowing else [])])
            if code != 0:
                raise RuntimeError(f"synth failed for {codec}")
        return target / "drum.avi", target / "window.json"
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        return None
    source, window = render(folder, seconds, "ffv1")  # type: ignore[misc]
    name, options = FFMPEG_CODECS[codec]
    target = folder / f"{codec}_{seconds:g}" / name
    target.parent.mkdir(parents=True, exist_ok=True)
    if not target.exists():
        subprocess.run([ffmpeg, "-hide_banner", "-loglevel", "error", "-y", "-i", str(source), *options,
                        str(target)], check=True)
    return target, window


def bench_video(video: Path, window: Path, out: Path, repeats: int) -> dict:
    """Best-of-``repeats`` grab loop and analyze process on one file."""
    grabs, runs = [], []
    n = 0
    for _ in range(repeats):
        n, wall, cpu = grab_loop(video)
        grabs.append((wall, cpu))
        shutil.rmtree(out, ignore_errors=True)
        runs.append(run_command(["analyze", str(video), "--window", str(window), "--out", str(out)]))
    summary = json.loads((out / "summary.json").read_text())
    best = min(runs, key=lambda r: r["wall_s"])
    return {"frames": n, "frames_analysed": summary["frames_analysed"],
            "garbage": summary["garbage_frames"]["count"],
            "decoder_log": summary["garbage_frames"]["decoder_errors"]["method"],
            "grab_wall_s": min(g[0] for g in grabs), "grab_cpu_s": min(g[1] for g in grabs),
            "analyze_wall_s": best["wall_s"], "analyze_cpu_s": min(r["cpu_s"] for r in runs),
            "rss_mib": max(r["rss_mib"] for r in runs)}


def split(short: dict, long: dict) -> dict:
    """The issue's per-frame rate and fixed cost of a codec from its short and long files."""
    frames = long["frames"] - short["frames"]
    grab_per_frame = (long["grab_wall_s"] - short["grab_wall_s"]) / frames
    analyze_per_frame = (long["analyze_wall_s"] - short["analyze_wall_s"]) / frames
    fixed = short["analyze_wall_s"] - analyze_per_frame * short["frames"] - (
        short["grab_wall_s"] - grab_per_frame * short["frames"])
    return {"per_frame_ratio": grab_per_frame / analyze_per_frame, "fixed_s": fixed,
            "grab_ms_per_frame": 1e3 * grab_per_frame, "analyze_ms_per_frame": 1e3 * analyze_per_frame}


def bench_flow(work: Path, *, reference: bool) -> dict | None:
    """flow (default and, with ``reference``, every pair) and analyze on a 60 s flowing drum."""
    made = render(work, 60.0, "xvid", flowing=True)
    if made is None:
        return None
    video, _ = made
    out = work / "flow_out"
    result: dict = {"video": "60 s flowing layer, MPEG-4"}
    runs = [("analyze", ["analyze", str(video), "--auto-window", "--out", str(work / "flow_analyze")]),
            ("flow", ["flow", str(video), "--out", str(out)])]
    if reference:
        runs.append(("flow_all", ["flow", str(video), "--pairs", "all", "--out", str(work / "flow_all")]))
    for name, args in runs:
        target = Path(args[args.index("--out") + 1])
        shutil.rmtree(target, ignore_errors=True)
        result[name] = run_command(args)
        if name.startswith("flow"):
            s = json.loads((target / "summary.json").read_text())
            result[name].update(rpm=s["rpm"], delta0_px=s["delta0_px"], pairs=s["frames"]["pairs"],
                                max_surface_speed_px_s=s["max_surface_speed_px_s"])
    return result


HEAD = ("codec", "video", "frames", "bare decode s (CPU s)", "analyze s (CPU s)", "whole process analyze / decode",
        "per-frame rate vs decode", "fixed cost s", "garbage frames", "decoder log", "peak RSS MiB")


def table(rows: list[dict]) -> list[str]:
    lines = ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    for r in rows:
        per = f"{r['per_frame_ratio']:.2f}" if "per_frame_ratio" in r else ""
        fixed = f"{r['fixed_s']:.2f}" if "fixed_s" in r else ""
        lines.append("| " + " | ".join([
            CODEC_NAMES.get(r["codec"], r["codec"]), r["video"], str(r["frames"]),
            f"{r['grab_wall_s']:.2f} ({r['grab_cpu_s']:.2f})", f"{r['analyze_wall_s']:.2f} ({r['analyze_cpu_s']:.2f})",
            f"{r['grab_wall_s'] / r['analyze_wall_s']:.2f}", per, fixed, str(r["garbage"]), r["decoder_log"],
            f"{r['rss_mib']:.0f}"]) + " |")
    return lines


def flow_lines(flow: dict | None) -> list[str]:
    if not flow:
        return []
    a, f = flow["analyze"], flow["flow"]
    lines = ["", f"flow on the {flow['video']} video: {f['wall_s']:.1f} s ({f['cpu_s']:.1f} CPU s, {f['pairs']} pairs), "
             f"{f['wall_s'] / a['wall_s']:.2f} x analyze's {a['wall_s']:.1f} s on the same file; "
             f"drum speed {f['rpm']:.3f} rpm, layer {f['delta0_px']:.1f} px"]
    if "flow_all" in flow:
        r = flow["flow_all"]
        lines[-1] += (f"; every pair ({r['pairs']} pairs, {r['wall_s']:.0f} s): {r['rpm']:.3f} rpm "
                      f"({100 * (f['rpm'] / r['rpm'] - 1):+.2f} %), {r['delta0_px']:.1f} px "
                      f"({100 * (f['delta0_px'] / r['delta0_px'] - 1):+.1f} %)")
    return lines


def markdown(report: dict) -> str:
    """The table (and the flow line) of a report written by :func:`main` (``--json``)."""
    return "\n".join([report["note"], "", *table(report["rows"]), *flow_lines(report.get("flow"))]) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--codecs", default="ffv1,mjpg,xvid,h264,dv",
                        help="comma-separated, from ffv1, mjpg, xvid, h264, dv (default all)")
    parser.add_argument("--short-s", type=float, default=60.0)
    parser.add_argument("--long-s", type=float, default=300.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--no-flow", action="store_true", help="skip the flow part")
    parser.add_argument("--no-flow-reference", action="store_true", help="skip flow --pairs all (minutes)")
    parser.add_argument("--keep", metavar="DIR", help="keep (and reuse) the videos in DIR")
    parser.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    parser.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    args = parser.parse_args(argv)

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bv-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    rows: list[dict] = []
    skipped: list[str] = []
    flow = None
    try:
        for codec in args.codecs.split(","):
            pair = []
            for seconds in (args.short_s, args.long_s):
                made = render(work, seconds, codec)
                if made is None:
                    skipped.append(codec)
                    print(f"{codec}: skipped (encoding it needs Debian's ffmpeg)", file=sys.stderr)
                    break
                video, window = made
                row = {"codec": codec, "video": f"{seconds:g} s",
                       **bench_video(video, window, work / f"{codec}_{seconds:g}_out", args.repeats)}
                rows.append(row)
                pair.append(row)
                print(" | ".join(table([row])[-1:]) + f" | load {os.getloadavg()[0]:.2f}", file=sys.stderr)
            if len(pair) == 2:
                pair[0].update(split(pair[0], pair[1]))
        if not args.no_flow:
            flow = bench_flow(work, reference=not args.no_flow_reference)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    load_after = os.getloadavg()
    note = (f"720x480, 30 fps drum videos; whole `blendvision analyze` processes (start-up included, default "
            f"settings) against a bare `grab()` loop over the same file in the same run, best of {args.repeats} "
            f"alternating rounds; per-frame rate and fixed cost from the {args.short_s:g} s and {args.long_s:g} s "
            f"files of each codec; OpenCV {cv2.__version__}; {os.cpu_count()} cores; {started}-"
            f"{time.strftime('%H:%M', time.gmtime())} UTC; load average {load_before[0]:.2f} before, "
            f"{load_after[0]:.2f} after" + (f"; skipped (no ffmpeg): {', '.join(skipped)}" if skipped else ""))
    report = {"note": note, "rows": rows, "flow": flow}
    text = markdown(report)
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
