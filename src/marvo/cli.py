"""The ``marvo`` command. Parses arguments and calls one function per subcommand; holds no logic.

Each subcommand names its handler in ``marvo.commands`` as ``"module:function"``; the handler is imported
lazily (so ``marvo --help`` stays fast) and called with the parsed options as keyword arguments. A ``MarvoError``
becomes a one-line message on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import sys

from marvo.commands import arguments
from marvo.errors import MarvoError


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("marvo")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def _handler(sub: argparse.ArgumentParser, target: str) -> None:
    sub.set_defaults(_handler=target)


def _matchers() -> list[str]:
    from marvo.matching.registry import MATCHERS

    return sorted(MATCHERS)


def _imu_grades() -> list[str]:
    from marvo.sim.imu import IMU_GRADES

    return list(IMU_GRADES)


def _seabeds() -> list[str]:
    from marvo.sim.scene import SEABEDS

    return list(SEABEDS)


def _models() -> tuple[str, ...]:
    from marvo.matching.presets import MODELS

    return MODELS


def _presets() -> list[str]:
    from marvo.matching.presets import PRESETS

    return list(PRESETS)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``marvo: error: ...``) and exit code 2, like a
    ``MarvoError``; ``--help`` shows the usage."""

    def error(self, message: str):
        self.exit(2, f"marvo: error: {self.prog.removeprefix('marvo ')}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="marvo", description="MARVO underwater visual-inertial-barometric odometry")
    p.add_argument("--version", action="version", version=f"marvo {_version()}")
    cmd = p.add_subparsers(dest="command", metavar="COMMAND")

    # demo
    s = cmd.add_parser("demo", help="the whole pipeline on a generated dive, with a report")
    s.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    s.add_argument("--seconds", type=float, default=20.0, help="length of the generated dive")
    s.add_argument("--seed", type=int, default=0, help="seed of the generated dive (default 0)")
    _handler(s, "marvo.commands.demo:demo_command")

    # synth
    synth = cmd.add_parser("synth", help="synthetic underwater data").add_subparsers(dest="synth_command", metavar="KIND")
    s = synth.add_parser("dive", help="simulate a dive: camera, depth, water fields, IMU, pressure, ground truth")
    s.add_argument("out", help="output sequence folder")
    s.add_argument("--seconds", type=float, default=30.0, help="length of the dive in seconds (default 30)")
    s.add_argument("--seed", type=int, default=0, help="seed of the seabed, trajectory, water and sensor noise (default 0)")
    s.add_argument("--water", type=arguments.water, default="3C", help="Jerlov type: I IA IB II III 1C 3C 5C 7C 9C (default 3C)")
    s.add_argument("--trajectory", choices=["survey", "transect", "loop"], default="survey",
                   help="lawnmower survey, straight transect or closed loop (default survey)")
    s.add_argument("--resolution", type=arguments.resolution, default=(640, 480), help="WxH (default 640x480)")
    s.add_argument("--rate", type=float, default=10.0, help="camera rate in Hz (default 10)")
    s.add_argument("--camera", choices=["down", "forward"], default="down",
                   help="down-looking or forward-looking camera (default down)")
    s.add_argument("--altitude", type=float, default=None,
                   help="metres above the seabed (default: drawn from --seed, 2.2-3.0 down, 2.5-3.5 forward)")
    s.add_argument("--lights", choices=["none", "spot", "pair"], default="none",
                   help="vehicle lamps fixed to the camera: none, one spot above the lens, or a pair either side")
    s.add_argument("--lamp-power", type=float, default=20.0,
                   help="each lamp's on-axis irradiance at 1 m, relative to the daylight on the seabed (default 20)")
    s.add_argument("--daylight", type=float, default=1.0,
                   help="ambient light on the seabed as a fraction of the drawn one: 1 (default), small at depth or night")
    s.add_argument("--compression", choices=["none", "jpeg", "h264"], default="none",
                   help="record the frames through JPEG stills or H.264 video (x264, needs marvo[video]) as a "
                        "vehicle's recorder does (default none)")
    s.add_argument("--quality", type=int, default=85,
                   help="recording quality 1-100 (default 85): JPEG's quality, or H.264 at CRF 0.51 x (100 - Q)")
    s.add_argument("--seabed", choices=_seabeds(), default="mixed",
                   help="the ground: mixed (default: sand, rubble, mud, algae and debris), a single kind, or a "
                        "structure the dive starts over (pipeline, wreck)")
    s.add_argument("--imu-grade", choices=_imu_grades(), default="adis16448",
                   help="the IMU part: EuRoC's ADIS16448 (default), or a navigation (HG9900), tactical (HG1700) or "
                        "MEMS (MTi-1) part; docs/simulator.md has their noise and bias figures")
    s.add_argument("--imu-seed", type=int, default=None, metavar="N",
                   help="draw the IMU noise from this seed instead of --seed: the same images, poses and pressure "
                        "under another IMU noise draw (default: --seed's)")
    s.add_argument("--seabed-depth", type=float, default=15.0,
                   help="water depth of the seabed in metres, 2-200 (default 15); shallow dives show --caustics")
    s.add_argument("--caustics", action="store_true",
                   help="sunlight caustics of the surface waves on the seabed's daylight, fading with depth and turbidity")
    s.add_argument("--snow", type=float, default=0.0, metavar="DENSITY",
                   help="marine snow, particles per cubic metre (default 0: none), lit by the lamps and the daylight")
    s.add_argument("--exposure-ms", type=float, default=0.0, metavar="MS",
                   help="shutter time in ms: motion blur over the exposure (default 0: none)")
    s.add_argument("--forward-scatter", type=float, default=0.0, metavar="STRENGTH",
                   help="small-angle scattering blur of the seabed, growing with range and turbidity (Wells' MTF): the "
                        "scattering coefficient over the least attenuated channel's beta_D, 0-5 (default 0: none; "
                        "0.5-0.9 physical, docs/simulator.md)")
    s.add_argument("--auto-exposure", action="store_true",
                   help="meter every frame and follow it with a first-order lag, with exposure jitter and the noise "
                        "of the analog gain; per-frame gains in mav0/cam0/exposure.csv (default: locked at the start)")
    s.add_argument("--exposure-tau", type=float, default=0.5, metavar="S",
                   help="the auto-exposure's time constant in seconds (default 0.5; 0: the next frame takes the meter)")
    s.add_argument("--exposure-jitter", type=float, default=0.01, metavar="F",
                   help="per-frame exposure jitter with --auto-exposure, rms of the log gain (default 0.01: 1 %%)")
    s.add_argument("--overwrite", action="store_true", help="replace a sequence already in OUT (default: refuse)")
    _handler(s, "marvo.commands.synth:dive_command")
    s = synth.add_parser("underwater", help="turn in-air RGB-D frames into underwater frames (SyreaNet-style)")
    s.add_argument("input", help="TUM RGB-D folder, or a folder with color/ (or rgb/) and depth/")
    s.add_argument("out", help="output sequence folder")
    s.add_argument("--water", type=arguments.water, default=None, help="Jerlov type (default: one drawn from --seed for the whole input)")
    s.add_argument("--seed", type=int, default=0, help="seed of the water draw and the sensor noise (default 0)")
    s.add_argument("--depth-scale", type=float, default=None, help="depth units per metre (default: camera.yaml depth_scale, else 5000 for TUM, 1000 otherwise)")
    s.add_argument("--intrinsics", type=arguments.intrinsics, default=None, help="fx,fy,cx,cy (default: IN/camera.yaml or IN/intrinsics.txt)")
    _handler(s, "marvo.commands.synth:underwater_command")

    # match
    s = cmd.add_parser("match", help="match two images, or a list of pairs")
    s.add_argument("image0", nargs="?", help="first image (or give --pairs)")
    s.add_argument("image1", nargs="?", help="second image")
    s.add_argument("--pairs", default=None, help="text file with lines 'img0 img1'")
    s.add_argument("--out", required=True, help="M.npz for one pair, a folder with --pairs")
    s.add_argument("--matcher", default=None, choices=_matchers(), help="matcher (default: marvo)")
    s.add_argument("--viz", default=None, help="draw the matches to this PNG")
    _handler(s, "marvo.commands.match:match_command")

    # run
    s = cmd.add_parser("run", help="visual-inertial-barometric odometry on a sequence")
    s.add_argument("sequence", help="sequence folder (marvo synth dive output, EuRoC/ASL or TUM RGB-D layout)")
    s.add_argument("--out", required=True, help="output folder: trajectory, summary.json, report")
    s.add_argument("--matcher", default=None, choices=_matchers(),
                   help="front end (default: marvo, the learned matcher with its shipped weights; orb for ORB on CLAHE frames; docs/odometry.md)")
    s.add_argument("--no-imu", action="store_true", help="leave the IMU out (vision and pressure only)")
    s.add_argument("--no-pressure", action="store_true", help="leave the pressure-depth prior out")
    s.add_argument("--no-pgo", action="store_true", help="no loop closures and no pose-graph optimisation")
    s.add_argument("--no-vision", action="store_true",
                   help="match no frames: IMU, pressure and the vehicle model only (the baseline vision is measured against)")
    s.add_argument("--viz", action="store_true", help="also draw the trajectory and matches to PNG")
    s.add_argument("--calibration", action="append", metavar="FILE",
                   help="camera or IMU calibration replacing the sequence's own: a Kalibr camchain or imu YAML, "
                        "or a EuRoC sensor.yaml (repeat for both; docs/formats.md)")
    s.add_argument("--time-offset", type=float, default=None, metavar="S",
                   help="camera-IMU time offset in seconds, Kalibr's timeshift_cam_imu (t_imu = t_cam + S); "
                        "default: the calibration's, else 0")
    s.add_argument("--weights", default=None, metavar="PATH",
                   help="weights for the learned matcher (marvo train matcher's export) instead of the shipped ones")
    s.add_argument("--config", default=None, metavar="FILE.yaml",
                   help="odometry settings overriding the defaults (any subset of marvo config show); "
                        "the flags above override the file")
    _handler(s, "marvo.commands.run:run_command")

    # eval
    config = cmd.add_parser("config", help="the odometry's settings").add_subparsers(dest="config_command", metavar="ACTION")
    s = config.add_parser("show", help="print every odometry setting with its default, as YAML for marvo run --config")
    _handler(s, "marvo.commands.config:show_command")

    s = cmd.add_parser("eval", help="ATE / RPE / drift of a trajectory against ground truth")
    s.add_argument("estimate", help="TUM trajectory")
    s.add_argument("groundtruth", help="TUM trajectory or a sequence folder with ground truth")
    s.add_argument("--align", choices=["se3", "sim3"], default="se3",
                   help="alignment before the errors: rigid (se3, default) or with scale (sim3)")
    s.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    _handler(s, "marvo.commands.eval:eval_command")

    # pgo
    pgo = cmd.add_parser("pgo", help="pose-graph optimisation").add_subparsers(dest="pgo_command", metavar="ACTION")
    s = pgo.add_parser("optimize", help="optimise a g2o or TORO pose graph")
    s.add_argument("input", help="g2o or TORO pose graph, 2-D or 3-D (edge-only files: the edges are chained)")
    s.add_argument("--out", required=True, help="optimised graph, written as g2o")
    s.add_argument("--method", default="default", help="gn lm lago+lm chordal+lm shonan+lm rl+lm default (default: default)")
    _handler(s, "marvo.commands.pgo:optimize_command")

    # train
    train = cmd.add_parser("train", help="train the matcher or the PGO agent").add_subparsers(dest="train_command", metavar="WHAT")
    s = train.add_parser("matcher")
    s.add_argument("--model", default="marvo", choices=_models(), help="marvo, its ablation without L_phys, or plain LoFTR")
    s.add_argument("--preset", default="small", choices=_presets(), help="model size (default small; docs/matching.md)")
    s.add_argument("--out", default="runs/matcher", help="run folder: checkpoints, log, exported weights")
    s.add_argument("--steps", type=int, default=None, help="training steps in all (default: the preset's schedule)")
    s.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    s.add_argument("--devices", default="auto", help="GPUs per node for DDP, or auto")
    s.add_argument("--num-nodes", type=int, default=1, help="nodes for multi-node DDP (default 1)")
    s.add_argument("--stage", choices=["pretrain", "finetune", "para"], default="pretrain",
                   help="finetune: CNN stem to layer2 frozen, LR x 0.3, RGB-D pairs weighted up (needs --init); "
                        "para: PARA alone trained on the --init matcher, every other layer frozen")
    s.add_argument("--init", default=None, help="checkpoint to start from (fine-tuning)")
    s.add_argument("--physical-fields", action="store_true",
                   help="PARA's beta, B_inf and z learn from L_phys and L_photo alone: the matching loss does "
                        "not reach them through Gamma (a resumed run keeps it)")
    s.add_argument("--resume-from", default=None, metavar="STATE",
                   help="continue a run from its training state (OUT/<model>-<preset>.state.pt, or the shipped "
                        "marvo/weights/matcher/<model>-small.state.pt) on any machine, in --out")
    s.add_argument("--rgbd", action="append", default=[], help="RGB-D folder to add to the training pairs")
    s.add_argument("--seed", type=int, default=0, help="seed of the pair stream (below 1,000,000: the held-out split)")
    s.add_argument("--resolution", type=arguments.resolution, default=None,
                   help="WxH the model trains and later matches at (default: the preset's size)")
    _handler(s, "marvo.commands.train:matcher_command")
    s = train.add_parser("pgo")
    s.add_argument("--out", default="runs/pgo", help="run folder: checkpoints, log, policy")
    s.add_argument("--steps", type=int, default=None, help="environment steps in all (default: the schedule's)")
    s.add_argument("--beta", type=float, default=0.5, help="log-weight of the orientation cost, Eq. 11 (default 0.5)")
    s.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    s.add_argument("--seed", type=int, default=0, help="seed of the generated training graphs")
    _handler(s, "marvo.commands.train:pgo_command")

    # vocabulary for the ORB-SLAM3 baseline
    s = cmd.add_parser("vocab", help="build a DBoW2 ORB vocabulary (ORBvoc.txt) from frames")
    s.add_argument("frames", nargs="+", help="image folders or sequence folders")
    s.add_argument("--out", required=True, help="vocabulary file to write (ORBvoc.txt text format)")
    s.add_argument("--k", type=int, default=10, help="branching factor of the tree (default 10)")
    s.add_argument("--levels", type=int, default=4, help="depth of the tree (default 4)")
    _handler(s, "marvo.commands.vocab:vocab_command")

    # bench
    s = cmd.add_parser("bench", help="benchmarks (results go to BENCHMARKS.md)")
    s.add_argument("what", choices=["synth", "matching", "vo", "pgo"], help="which benchmark")
    s.add_argument("--quick", action="store_true", help="a smaller, faster run (not written as the benchmark's table)")
    s.add_argument("--json", default=None, help="also write the results to this JSON file")
    s.add_argument("--no-write", action="store_true", help="do not update BENCHMARKS.md")
    m = s.add_argument_group("matching only")
    m.add_argument("--pairs", type=int, default=None, help="generated pairs per simulated split (default 48)")
    m.add_argument("--matchers", default=None, help="comma-separated subset of the matchers to run")
    m.add_argument("--weights", action="append", default=None, metavar="LABEL=PATH[,threshold=T][,resolution=WxH]",
                   help="also run these weights (exported .pt or Lightning last.ckpt) as matcher LABEL; repeatable")
    m.add_argument("--validation", action="store_true",
                   help="score on validation pairs (training seed range) to choose checkpoints; writes no BENCHMARKS.md")
    v = s.add_argument_group("vo only")
    v.add_argument("--resume", action="store_true",
                   help="keep the dives the --json file already holds (written after each dive) and run the rest")
    s.set_defaults(_handler="bench")
    return p


_BENCH = {
    "synth": "marvo.commands.bench:synth_command",
    "matching": "marvo.commands.bench:matching_command",
    "vo": "marvo.commands.bench:vo_command",
    "pgo": "marvo.commands.bench:pgo_command",
}
#: bench options of one bench other than ``matching`` (the rest of the bench-specific options are matching's)
_BENCH_ONLY = {"resume": "vo"}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, or a one-line usage error (_Parser.error)
        return int(e.code or 0)
    kwargs = {k: v for k, v in vars(args).items() if not k.startswith("_") and not k.endswith("command")}
    target = getattr(args, "_handler", None)
    if target is None:
        parser.print_help()
        return 2
    what = kwargs.pop("what", None) if target == "bench" else None
    if what is not None:
        target = _BENCH[what]
    module, func = target.split(":")
    try:
        fn = getattr(importlib.import_module(module), func)
        if what is not None:  # the bench options one kind of bench does not take: unset, or an error
            accepted = inspect.signature(fn).parameters
            for key in [k for k in kwargs if k not in accepted]:
                if kwargs.pop(key) not in (None, False):
                    owner = _BENCH_ONLY.get(key, "matching")
                    raise MarvoError(f"--{key.replace('_', '-')} applies to `marvo bench {owner}` only, not `marvo bench {what}`")
        rc = fn(**kwargs)
    except MarvoError as e:
        print(f"marvo: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("marvo: interrupted; outputs written so far are complete", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
