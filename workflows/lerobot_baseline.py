"""External baselines from LeRobot (ACT, Diffusion Policy), trained and rolled out by LeRobot's own code.

Training runs LeRobot's training script (``python -m lerobot.scripts.lerobot_train``) as a subprocess
on a LeRobotDataset written by :func:`recorder.lerobot_export.export_lerobot`; nothing of ACT or
Diffusion Policy is re-implemented here. The options we pass beyond LeRobot's defaults, and why:

- ``--policy.pretrained_backbone_weights=null``: the machines this runs on are offline, so the
  ImageNet ResNet-18 download would fail; the backbone is trained from scratch, as LiMA's tokenizer is.
- ACT ``--policy.chunk_size=32 --policy.n_action_steps=8``: the chunk LiMA tiny predicts (32 steps), and
  the prefix the evaluator executes before asking again (``EvalConfig.execute_steps``), instead of ACT's
  Aloha defaults (100 / 100). Diffusion ``--policy.horizon=32 --policy.n_action_steps=8`` likewise
  (its ``n_obs_steps=2`` is kept).
- ``--policy.device=cpu`` unless told otherwise, ``--policy.push_to_hub=false``, ``--wandb.enable=false``
  (offline), ``--dataset.video_backend=pyav`` (torchcodec needs system FFmpeg libraries that may be absent),
  ``--num_workers=0`` by default (decoding in the trainer process; small machines), ``--save_freq=0``
  (only the final checkpoint) unless a frequency is given.

:class:`LeRobotEvalPolicy` loads the trained ``pretrained_model`` folder with LeRobot's own API (the policy
class from its registry, ``from_pretrained``, and the saved pre/post-processor pipelines through
``make_pre_post_processors``) and converts our :class:`~robots.rig.Observation` with LeRobot's
``prepare_observation_for_inference`` (the conversion its own robot rollout uses).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from robots.errors import ConfigError
from workflows.errors import HarnessError, InputNotFoundError
from workflows.eval_policy import EvalPolicy

POLICY_TYPES = ("act", "diffusion")

# Non-default options per policy type (see the module docstring for the reasons).
_POLICY_OPTIONS: dict[str, tuple[str, ...]] = {
    "act": ("--policy.chunk_size=32", "--policy.n_action_steps=8"),
    "diffusion": ("--policy.horizon=32", "--policy.n_action_steps=8"),
}
_STEP_LOG = re.compile(r"step:(\d+)\S* .*?updt_s:([\d.]+) data_s:([\d.]+)")


def training_command(
    dataset_root: str | Path,
    train_dir: str | Path,
    policy_type: str = "act",
    steps: int = 20_000,
    batch_size: int = 8,
    seed: int = 0,
    device: str = "cpu",
    num_workers: int = 0,
    save_freq: int = 0,
    log_freq: int | None = None,
    extra_args: Sequence[str] = (),
) -> list[str]:
    """The LeRobot training command line (``extra_args`` come last, so they override ours)."""
    if policy_type not in POLICY_TYPES:
        raise ConfigError(f"unknown LeRobot policy type {policy_type!r}; choose one of {POLICY_TYPES}")
    if steps < 1 or batch_size < 1:
        raise ConfigError(f"steps and batch_size must be >= 1, got steps={steps}, batch_size={batch_size}")
    root = Path(dataset_root)
    return [
        sys.executable, "-m", "lerobot.scripts.lerobot_train",
        f"--dataset.repo_id=local/{root.name}", f"--dataset.root={root}", "--dataset.video_backend=pyav",
        f"--policy.type={policy_type}", f"--policy.device={device}", "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null", *_POLICY_OPTIONS[policy_type],
        "--wandb.enable=false", f"--output_dir={train_dir}", f"--steps={steps}", f"--batch_size={batch_size}",
        f"--seed={seed}", f"--num_workers={num_workers}", f"--save_freq={save_freq}",
        f"--log_freq={log_freq or max(1, steps // 50)}",
        *extra_args,
    ]  # fmt: skip


def _run_trainer(cmd: list[str], env: dict, log_file: Path, max_minutes: float | None, log):
    """Run LeRobot's trainer, its output into ``log_file``; stopped at ``max_minutes``. Returns (exit
    code, whether the budget stopped it, LeRobot's (step, update s, data s) log lines)."""
    per_step: list[tuple[int, float, float]] = []
    with open(log_file, "w") as f:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        assert proc.stdout is not None
        timer = None
        if max_minutes is not None:
            timer = threading.Timer(60.0 * max_minutes, proc.terminate)
            timer.start()
        for line in proc.stdout:
            f.write(line)
            if m := _STEP_LOG.search(line):
                per_step.append((int(m[1]), float(m[2]), float(m[3])))
                log(f"[baseline] {line.strip()}")
        rc = proc.wait()
        budget_hit = timer is not None and timer.finished.is_set() and not timer.is_alive()
        if timer is not None:
            timer.cancel()
    return rc, budget_hit, per_step


def train_lerobot_policy(
    dataset_root: str | Path,
    out_dir: str | Path,
    policy_type: str = "act",
    steps: int = 20_000,
    batch_size: int = 8,
    seed: int = 0,
    extra_args: Sequence[str] = (),
    device: str = "cpu",
    num_workers: int = 0,
    save_freq: int = 0,
    log: Callable[[str], None] = print,
    max_minutes: float | None = None,
) -> Path:
    """Train ``policy_type`` with LeRobot's trainer on the LeRobotDataset at ``dataset_root``.

    LeRobot writes its run under ``out_dir/train`` (it refuses an existing folder, so a second run needs
    a new ``out_dir``); the log goes to ``out_dir/train.log`` and the command, wall time and LeRobot's
    own per-step times to ``out_dir/baseline.json``. Returns the final ``pretrained_model`` folder.

    ``max_minutes``: a wall-clock budget (LeRobot's trainer has none): at the deadline the trainer is
    stopped and its last saved checkpoint (every ``save_freq`` steps, so set one) is the result.
    """
    if max_minutes is not None and (max_minutes <= 0 or save_freq < 1):
        raise ConfigError(
            f"max_minutes={max_minutes} needs max_minutes > 0 and save_freq >= 1 (got {save_freq})"
        )
    if policy_type not in POLICY_TYPES:
        raise ConfigError(f"unknown LeRobot policy type {policy_type!r}; choose one of {POLICY_TYPES}")
    root = Path(dataset_root)
    if not (root / "meta" / "info.json").is_file():
        raise InputNotFoundError(f"{root} is not a LeRobotDataset (no meta/info.json); export episodes first")
    out = Path(out_dir)
    train_dir = out / "train"
    if train_dir.exists():
        raise FileExistsError(f"{train_dir} exists: LeRobot does not overwrite a run; choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    cmd = training_command(root, train_dir, policy_type, steps, batch_size, seed, device, num_workers,
                           save_freq, extra_args=extra_args)  # fmt: skip
    # offline: the dataset is local, and nothing may be fetched from the Hub
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "TOKENIZERS_PARALLELISM": "false"}
    log("[baseline] " + " ".join(cmd))
    t0 = time.perf_counter()
    rc, budget_hit, per_step = _run_trainer(cmd, env, out / "train.log", max_minutes, log)
    wall = time.perf_counter() - t0
    if budget_hit:
        log(f"[baseline] stopped at the {max_minutes:g} min budget; using the last saved checkpoint")
        rc = 0
        ckpts = sorted(p for p in (train_dir / "checkpoints").glob("[0-9]*") if p.is_dir())
        if not ckpts:
            raise HarnessError(f"no checkpoint was saved within {max_minutes:g} min; lower save_freq")
        steps = int(ckpts[-1].name)
        model_override = ckpts[-1] / "pretrained_model"
    else:
        model_override = None
    if rc != 0:
        tail = (out / "train.log").read_text().splitlines()[-25:]
        raise HarnessError(
            f"LeRobot training failed (exit {rc}); see {out / 'train.log'}:\n" + "\n".join(tail)
        )
    model = model_override or pretrained_model_dir(train_dir)
    updt = [u for _, u, _ in per_step]
    data = [d for _, _, d in per_step]
    summary = {
        "policy_type": policy_type,
        "dataset": str(root),
        "command": cmd,
        "steps": steps,
        "batch_size": batch_size,
        "wall_s": wall,
        # LeRobot's own meters (means over each log interval): forward+backward+step, and data loading
        "update_s_per_step": float(np.mean(updt)) if updt else None,
        "data_s_per_step": float(np.mean(data)) if data else None,
        "pretrained_model": str(model),
    }
    (out / "baseline.json").write_text(json.dumps(summary, indent=2))
    log(f"[baseline] trained {policy_type} for {steps} steps in {wall:.1f} s wall; model in {model}")
    return model


def train_baseline_from_episodes(
    episodes_dir: str | Path,
    out_dir: str | Path,
    policy_type: str = "act",
    log: Callable[[str], None] = print,
    **train_kwargs,
) -> Path:
    """``lima baseline-train``: export the folder's episodes to ``out_dir/dataset`` (LeRobot's format,
    through :func:`recorder.lerobot_export.export_lerobot`), then :func:`train_lerobot_policy` on it."""
    from recorder.errors import EpisodeFormatError
    from recorder.lerobot_export import export_lerobot

    if policy_type not in POLICY_TYPES:
        raise ConfigError(f"unknown LeRobot policy type {policy_type!r}; choose one of {POLICY_TYPES}")
    src, out = Path(episodes_dir), Path(out_dir)
    paths = sorted(src.glob("episode_*.h5"))
    if not paths:
        raise EpisodeFormatError(f"no finished episode files (episode_*.h5) in {src}")
    dataset = out / "dataset"
    if dataset.exists():
        raise FileExistsError(f"{dataset} exists; choose a new --out")
    export_lerobot(paths, dataset, repo_id=f"local/{out.name}", log=log)
    return train_lerobot_policy(dataset, out, policy_type, log=log, **train_kwargs)


def trained_image_size(run: str | Path) -> int | None:
    """The square camera resolution a trained run saw (None: no cameras, or non-square ones), read from
    its ``config.json`` without loading the model, so ``lima eval`` can render at it."""
    cfg = json.loads((pretrained_model_dir(run) / "config.json").read_text())
    shapes = {tuple(f["shape"][1:]) for f in cfg["input_features"].values() if f["type"] == "VISUAL"}
    if len(shapes) == 1 and (hw := shapes.pop())[0] == hw[1]:
        return int(hw[0])
    return None


def pretrained_model_dir(run: str | Path) -> Path:
    """The ``pretrained_model`` folder of a run: ``RUN`` from :func:`train_lerobot_policy`, LeRobot's
    output folder (its last checkpoint), or a ``pretrained_model`` folder itself."""
    run = Path(run)
    for cand in (run, run / "pretrained_model", run / "checkpoints" / "last" / "pretrained_model",
                 run / "train" / "checkpoints" / "last" / "pretrained_model"):  # fmt: skip
        if (cand / "config.json").is_file() and (cand / "model.safetensors").is_file():
            return cand
    raise InputNotFoundError(
        f"{run} holds no trained LeRobot model (looked for config.json + model.safetensors in it, "
        "pretrained_model/, checkpoints/last/pretrained_model/ and train/checkpoints/last/pretrained_model/)"
    )


def _run_name(path: Path) -> str:
    """The run's folder name, also when given LeRobot's ``train/checkpoints/<step>/pretrained_model``."""
    for part in reversed(path.absolute().parts):
        if part not in ("pretrained_model", "last", "checkpoints", "train") and not part.isdigit():
            return part
    return path.name


class LeRobotEvalPolicy(EvalPolicy):
    """A LeRobot policy trained by :func:`train_lerobot_policy`, behind the evaluator's interface.

    ``mode="chunk"`` (ACT's default here): each ``act`` is one forward (``predict_action_chunk``) whose
    whole de-normalized chunk is returned; the evaluator executes ``execute_steps`` of it and asks again,
    the same harness LiMA runs in. ``mode="step"`` (Diffusion's default): LeRobot's own rollout loop, one
    ``select_action`` per control step, so the policy keeps its observation history and action queue and
    re-plans every ``n_action_steps`` (Diffusion Policy needs this for its ``n_obs_steps`` history).

    Camera images are resized (area interpolation, as LiMA's policy does) when the rig renders at another
    resolution than the policy was trained on.
    """

    def __init__(
        self,
        run: str | Path,
        mode: str | None = None,
        device: str = "cpu",
        camera_names: Sequence[str] | None = None,
    ):
        """``camera_names``: the rig's cameras, checked against the policy's now (else at the first act)."""
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies import make_pre_post_processors
        from lerobot.policies.factory import get_policy_class

        self.model_dir = pretrained_model_dir(run)
        cfg = PreTrainedConfig.from_pretrained(self.model_dir)
        cfg.device = device
        self.config = cfg
        self.policy = get_policy_class(cfg.type).from_pretrained(self.model_dir, config=cfg)
        self.policy.eval()
        overrides = {"device_processor": {"device": device}}
        self.preprocessor, self.postprocessor = make_pre_post_processors(
            cfg, pretrained_path=str(self.model_dir), preprocessor_overrides=overrides,
            postprocessor_overrides=overrides,
        )  # fmt: skip
        self.mode = mode or ("chunk" if cfg.type == "act" else "step")
        if self.mode not in ("chunk", "step"):
            raise ConfigError(f"mode must be 'chunk' or 'step', got {self.mode!r}")
        if self.mode == "chunk" and cfg.type != "act":
            raise ConfigError(f"mode 'chunk' is for ACT; {cfg.type} keeps an observation history: use 'step'")
        self.device = torch.device(device)
        self.name = f"lerobot-{cfg.type}:{_run_name(Path(run))}"
        self.state_key = "observation.state"
        if self.state_key not in cfg.input_features or cfg.input_features[self.state_key].shape != (56,):
            raise ConfigError(f"{self.model_dir}: the policy has no 56-D observation.state input")
        if cfg.output_features.get("action") is None or cfg.output_features["action"].shape != (56,):
            raise ConfigError(f"{self.model_dir}: the policy does not output a 56-D action")
        # camera name -> (H, W) the policy was trained on
        prefix = "observation.images."
        self.cameras = {k[len(prefix) :]: tuple(f.shape[1:]) for k, f in cfg.image_features.items()}
        self.needs_images = bool(self.cameras)
        if camera_names is not None:
            self.check_cameras(camera_names)
        self._forward_s: list[float] = []
        self._steps = 0
        self._instruction = ""

    def check_cameras(self, camera_names: Sequence[str]) -> None:
        """Raise when the rig lacks a camera the policy was trained on."""
        missing = sorted(set(self.cameras) - set(camera_names))
        if missing:
            raise ConfigError(
                f"{self.name} was trained on cameras {sorted(self.cameras)}, but the rig renders "
                f"{list(camera_names)} (missing {missing})"
            )

    def reset(self, seed: int, instruction: str) -> None:
        import torch

        torch.manual_seed(seed)  # ACT's inference is deterministic; Diffusion samples noise
        self.policy.reset()
        self._instruction = instruction
        self._forward_s, self._steps = [], 0

    def _frame(self, observation) -> dict[str, np.ndarray]:
        import cv2

        self.check_cameras(list(observation.images))
        frame = {self.state_key: np.asarray(observation.q, dtype=np.float32)}
        for cam, (h, w) in self.cameras.items():
            img = np.asarray(observation.images[cam])
            if img.shape[:2] != (h, w):
                img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            frame[f"observation.images.{cam}"] = np.ascontiguousarray(img, dtype=np.uint8)
        return frame

    def act(self, observation) -> np.ndarray:
        import torch
        from lerobot.policies.utils import prepare_observation_for_inference

        from recorder.lerobot_export import ROBOT_TYPE

        t0 = time.perf_counter()
        with torch.inference_mode():
            batch = prepare_observation_for_inference(
                self._frame(observation), self.device, self._instruction, ROBOT_TYPE
            )
            batch = self.preprocessor(batch)
            if self.mode == "chunk":
                action = self.policy.predict_action_chunk(batch)  # (1, chunk, 56), normalized
            else:
                action = self.policy.select_action(batch)  # (1, 56), normalized
            action = self.postprocessor(action)
        out = action.detach().cpu().numpy().astype(np.float64).reshape(-1, 56)
        dt = time.perf_counter() - t0
        # a forward runs on every chunk call, and in step mode when the policy's action queue ran dry:
        # the first call after reset and every n_action_steps-th after it
        if self.mode == "chunk" or self._steps % self.config.n_action_steps == 0:
            self._forward_s.append(dt)
        self._steps += 1
        return out

    def timing(self) -> dict[str, float]:
        if not self._forward_s:
            return {}
        return {"inference_s": float(np.mean(self._forward_s)), "chunks": float(len(self._forward_s))}

    def close(self) -> None:
        self.policy = None
