"""One PNG that shows what a simulated dive looks like: a frame in its own water and again in a second
water type, its depth map, the top-view trajectory, the IMU and the pressure record."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import yaml

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_bytes


def _dive_record(seq: Path) -> dict:
    path = seq / "dive.yaml"
    if not path.is_file():
        raise MarvoError(f"{path}: missing; the contact sheet needs a sequence written by 'marvo synth dive'")
    with open(path) as f:
        record = yaml.safe_load(f)
    if not isinstance(record, dict) or "arguments" not in record:
        raise MarvoError(f"{path}: not a dive record (no 'arguments'); regenerate the dive with 'marvo synth dive'")
    return record


#: the dive options a title names when they differ from ``synth_dive``'s defaults, as ``marvo synth dive`` flags
_TITLE_OPTIONS = ("altitude", "lights", "daylight", "seabed", "snow", "caustics", "compression", "forward_scatter",
                  "auto_exposure", "exposure_ms")


def _flags(args: dict) -> str:
    import inspect

    from marvo.sim.dive import synth_dive

    defaults = {k: v.default for k, v in inspect.signature(synth_dive).parameters.items()}
    out = []
    for key in _TITLE_OPTIONS:
        if key in args and args[key] != defaults.get(key):
            flag = "--" + key.replace("_", "-")
            out.append(flag if args[key] is True else f"{flag} {args[key]:g}" if isinstance(args[key], float) else f"{flag} {args[key]}")
    return (" " + " ".join(out)) if out else ""


def write_contact_sheet(seq_dir, out_png, other_water: str = "9C", frame: int | None = None) -> Path:
    """Write the contact sheet of the dive in ``seq_dir`` to ``out_png``; returns its path.

    ``frame`` (default: the middle one) is shown as recorded and rendered again in ``other_water``
    (a Jerlov type), from the same pose, with the same scene, lamps and daylight, metered as the dive was.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from marvo.io.rotations import poses_to_matrices
    from marvo.io.sequence import Sequence
    from marvo.physics.water import sample_water
    from marvo.sim.camera import CameraRig
    from marvo.sim.dive import exposed_water, single_torch_thread
    from marvo.sim.lights import light_rig
    from marvo.sim.render import render_view
    from marvo.sim.scene import Seafloor
    from marvo.sim.trajectory import make_trajectory

    seq = Path(seq_dir)
    record = _dive_record(seq)
    args = record["arguments"]
    other = sample_water(np.random.default_rng([int(args["seed"]), 5]), other_water)
    with Sequence.open(seq) as s:
        if len(s) == 0 or s.groundtruth is None or s.imu is None or s.pressure is None:
            raise MarvoError(f"{seq}: needs frames, IMU, pressure and ground truth; regenerate it with 'marvo synth dive'")
        i = len(s) // 2 if frame is None else int(frame)
        if not 0 <= i < len(s):
            raise MarvoError(f"contact sheet: frame {i} is out of range; the sequence has {len(s)} frames")
        image, depth = s.image(i, "rgb"), s.depth(i)
        t_frame = int(s.timestamps_ns[i])
        gt_t, gt = s.groundtruth_t_ns, s.groundtruth
        k = int(np.argmin(np.abs(gt_t - t_frame)))
        T_WC = poses_to_matrices(gt[k:k + 1, 1:4], gt[k:k + 1, 4:8])[0] @ s.cam0.T_BS
        w, h = s.cam0.resolution
        scene = Seafloor(int(args["seed"]), seabed_depth_m=float(record["scene"]["seabed_depth_m"]),
                         seabed=record["scene"].get("seabed", "mixed"))
        lamps = light_rig(args.get("lights", "none"), float(args.get("lamp_power", 20.0)))
        with single_torch_thread():
            traj = make_trajectory(args["trajectory"], scene, float(args["seconds"]), int(args["seed"]), args["camera"],
                                   args.get("altitude"))
            rig = CameraRig(args["camera"], w, h, float(args["rate"]))
            other = exposed_water(other, float(args.get("daylight", 1.0)), scene, traj, rig, lamps,
                                  bool(args.get("auto_exposure", False)))
            again = render_view(scene, T_WC, s.cam0.K, w, h, other, rng=np.random.default_rng(0), lamps=lamps)["rgb"]
        cam_t = (s.timestamps_ns - s.timestamps_ns[0]) * 1e-9
        imu_t = (s.imu_t_ns - s.imu_t_ns[0]) * 1e-9
        depth_p = s.depth_from_pressure()
        p_t = (s.pressure_t_ns - s.pressure_t_ns[0]) * 1e-9
        gt_time = (gt_t - gt_t[0]) * 1e-9
        cams = poses_to_matrices(gt[:, 1:4], gt[:, 4:8])[:, :3, 3]
        imu = s.imu

        fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
        axes[0, 0].imshow(image)
        axes[0, 0].set_title(f"frame {i} (t = {cam_t[i]:.1f} s), water {args['water']}")
        axes[0, 1].imshow(again)
        axes[0, 1].set_title(f"same view rendered in water {other.type_name}")
        shown = np.where(depth > 0, depth, np.nan)
        im = axes[0, 2].imshow(shown, cmap="viridis")
        fig.colorbar(im, ax=axes[0, 2], fraction=0.046, label="z-depth [m]")
        axes[0, 2].set_title("metric depth (white: no hit)")
        for ax in axes[0]:
            ax.set_xticks([]); ax.set_yticks([])
        ax = axes[1, 0]
        ax.plot(cams[:, 0], cams[:, 1], lw=1, label=f"{args['trajectory']} (body)")
        ax.plot(cams[0, 0], cams[0, 1], "go", label="start")
        ax.plot(T_WC[0, 3], T_WC[1, 3], "r*", ms=12, label=f"camera at frame {i}")
        ax.set_aspect("equal"); ax.set_xlabel("x east [m]"); ax.set_ylabel("y north [m]")
        ax.set_title("trajectory, top view"); ax.legend(fontsize=8)
        ax = axes[1, 1]
        for c, name in enumerate("xyz"):
            ax.plot(imu_t, imu[:, 4 + c], lw=0.6, label=f"a_{name}")
        ax.set_xlabel("t [s]"); ax.set_ylabel("specific force [m/s^2]")
        ax2 = ax.twinx()
        ax2.plot(imu_t, imu[:, 3], "k", lw=0.6, label="w_z")
        ax2.set_ylabel("yaw rate w_z [rad/s]")
        ax.set_title("IMU (200 Hz)"); ax.legend(fontsize=8, loc="center left")
        ax = axes[1, 2]
        ax.plot(p_t, depth_p[:, 1], lw=0.6, label="from pressure")
        ax.plot(gt_time, -gt[:, 3], "k", lw=1, label="ground truth (body)")
        ax.invert_yaxis(); ax.set_xlabel("t [s]"); ax.set_ylabel("depth [m]")
        ax.set_title("pressure sensor as depth"); ax.legend(fontsize=8)
        fig.suptitle(f"{seq.name}: marvo synth dive --seed {args['seed']} --seconds {args['seconds']} "
                     f"--trajectory {args['trajectory']} --camera {args['camera']} --resolution {args['resolution']}"
                     + _flags(args))
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=80)
        plt.close(fig)
    out = Path(out_png)
    atomic_write_bytes(out, buf.getvalue())
    return out
