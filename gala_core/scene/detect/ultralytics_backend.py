"""The ``ultralytics`` detect backend: YOLO(-World) boxes on a sample's frames -> OBJECTS rows.

The paper runs YOLO-World on the scene frames and turns every detection into an object
``x_i = (p_i, c_i, s_i)``: position (box centre), label and attribute text. This module does
the first two; attribute text is filled in by a later stage (``attributes`` is ``[]`` here).

Offline by construction: ``YOLO_OFFLINE=true`` (and ``YOLO_AUTOINSTALL=false`` unless set) is
put into the environment before ultralytics is imported, a ``.pt`` path that does not exist is
a :class:`ConfigError` (ultralytics would otherwise try to download a file of that name), and
YOLO-World's ``set_classes`` is only called when the CLIP text encoder is already installed
*and* its weights are already on disk. See ``docs/ultralytics.md`` for how to supply weights.

Behaviour (see ``docs/ultralytics.md`` for the reasons):

* frames are decoded with PIL first; an unreadable one becomes the per-sample problem
  ``"frame <path>: unreadable (<error>)"`` and the sample goes on with its other frames;
* inference is batched across frames (of all samples that share a vocabulary);
* detections of one sample are merged across its frames by greedy, per-label NMS: in score
  order, a detection whose label matches a kept one and whose box IoU (pixel coordinates) is
  ``>= merge_iou`` is dropped. ``merge_iou: 0`` keeps only the best detection per label;
* ``object_id`` is ``<label>#<k>`` with ``k = 1, 2, ...`` per label; rows are ordered by label,
  then score (descending), then frame position, then box, which makes the output deterministic.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# Must happen before ultralytics is imported anywhere in this process.
os.environ["YOLO_OFFLINE"] = "true"
os.environ.setdefault("YOLO_AUTOINSTALL", "false")

from gala_core.config import PARAMS_FILE, require
from gala_core.errors import ConfigError

BACKEND = "ultralytics"
WHERE = "detect"  # params.yaml section, used in error messages

#: Keys of ``detect:`` this backend reads. All are required except ``filter_to_classes``.
KEYS = ("weights", "conf", "iou", "imgsz", "batch_size", "device", "max_det", "merge_iou",
        "filter_to_classes")

#: Values for a params.yaml ``detect:`` section (CPU, YOLO-World v2 small).
DEFAULTS: dict[str, Any] = {
    "weights": "models/yolov8s-worldv2.pt",
    "conf": 0.25,
    "iou": 0.7,
    "imgsz": 640,
    "batch_size": 8,
    "device": "cpu",
    "max_det": 100,
    "merge_iou": 0.5,
    "filter_to_classes": True,
}

RANDOM_INIT_SEED = 0  # torch seed for models built from a yaml (random weights)
_CLIP_VARIANT = "ViT-B/32"  # what ultralytics' WorldModel.get_text_pe loads


@dataclass(frozen=True)
class UltralyticsConfig:
    weights: str
    conf: float
    iou: float
    imgsz: int
    batch_size: int
    device: str
    max_det: int
    merge_iou: float
    filter_to_classes: bool = True


# ----------------------------------------------------------------------------- config


def _unit_interval(cfg: dict[str, Any], key: str) -> float:
    value = require(cfg, key, float, WHERE)
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"parameter '{WHERE}.{key}' must be between 0 and 1, got {value!r}",
                          path=PARAMS_FILE)
    return value


def _positive_int(cfg: dict[str, Any], key: str) -> int:
    value = require(cfg, key, int, WHERE)
    if value < 1:
        raise ConfigError(f"parameter '{WHERE}.{key}' must be >= 1, got {value!r}",
                          path=PARAMS_FILE)
    return value


def _check_device(device: str) -> None:
    d = device.strip().lower()
    if d == "cpu":
        return
    import torch

    if d == "mps":
        ok = bool(getattr(torch.backends, "mps", None) and torch.backends.mps.is_available())
    else:  # "cuda", "cuda:0", "0", "0,1"
        ok = torch.cuda.is_available()
    if not ok:
        raise ConfigError(f"parameter '{WHERE}.device' is {device!r} but that device is not "
                          "available here (use 'cpu')", path=PARAMS_FILE)


def validate_config(cfg: dict[str, Any]) -> UltralyticsConfig:
    """Check the ``detect:`` section; a :class:`ConfigError` names the offending key.

    Keys other than :data:`KEYS` (e.g. ``backend``, or another backend's keys) are ignored.
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"parameter '{WHERE}' must be a mapping", path=PARAMS_FILE)
    weights = require(cfg, "weights", str, WHERE)
    if not weights.strip():
        raise ConfigError(f"parameter '{WHERE}.weights' is empty", path=PARAMS_FILE)
    imgsz = _positive_int(cfg, "imgsz")
    if imgsz % 32:
        raise ConfigError(f"parameter '{WHERE}.imgsz' must be a multiple of 32 (the model "
                          f"stride), got {imgsz}", path=PARAMS_FILE)
    device = require(cfg, "device", (str, int), WHERE)
    if isinstance(device, bool) or not str(device).strip():
        raise ConfigError(f"parameter '{WHERE}.device' must be 'cpu' or a device name, got "
                          f"{device!r}", path=PARAMS_FILE)
    device = str(device).strip()
    _check_device(device)
    filter_to_classes = True
    if "filter_to_classes" in cfg:
        filter_to_classes = require(cfg, "filter_to_classes", bool, WHERE)
    return UltralyticsConfig(
        weights=weights.strip(),
        conf=_unit_interval(cfg, "conf"),
        iou=_unit_interval(cfg, "iou"),
        imgsz=imgsz,
        batch_size=_positive_int(cfg, "batch_size"),
        device=device,
        max_det=_positive_int(cfg, "max_det"),
        merge_iou=_unit_interval(cfg, "merge_iou"),
        filter_to_classes=filter_to_classes,
    )


# ----------------------------------------------------------------------------- model


def _import_ultralytics():
    os.environ["YOLO_OFFLINE"] = "true"
    import ultralytics
    from ultralytics.utils import checks

    # If ultralytics was imported before this module set the environment, its module-level
    # switches were computed already: make sure no pip install is ever attempted.
    checks.AUTOINSTALL = False
    checks.ONLINE = False
    return ultralytics


def load_model(cfg: UltralyticsConfig):
    """``ultralytics.YOLO(cfg.weights)`` without downloads; problems become ConfigErrors."""
    path = Path(cfg.weights)
    suffix = path.suffix.lower()
    if suffix not in (".pt", ".yaml", ".yml"):
        raise ConfigError(f"parameter '{WHERE}.weights' must be a .pt file or a model .yaml "
                          f"(e.g. yolov8s-worldv2.yaml), got {cfg.weights!r}", path=PARAMS_FILE)
    if suffix == ".pt" and not path.is_file():
        raise ConfigError(f"weights file not found (parameter '{WHERE}.weights'); nothing is "
                          "downloaded: put the .pt there, see docs/ultralytics.md",
                          path=cfg.weights)
    ultralytics = _import_ultralytics()
    import torch

    try:
        # A model yaml is built with random weights: seed them (without touching the global
        # RNG state) so that the same params give the same model and the same objects.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(RANDOM_INIT_SEED)
            model = ultralytics.YOLO(str(path) if path.is_file() else cfg.weights, verbose=False)
    except FileNotFoundError as exc:
        raise ConfigError(f"model file not found (parameter '{WHERE}.weights'): {exc}",
                          path=cfg.weights) from None
    except Exception as exc:  # noqa: BLE001 - corrupt .pt, bad yaml, old checkpoint
        raise ConfigError(f"cannot load model (parameter '{WHERE}.weights'): "
                          f"{type(exc).__name__}: {exc}", path=cfg.weights) from None
    if model.task not in ("detect", "segment"):
        raise ConfigError(f"model task is {model.task!r}; the ultralytics backend needs a "
                          f"detection model (parameter '{WHERE}.weights')", path=cfg.weights)
    return model


def _is_world(model) -> bool:
    from ultralytics.nn.tasks import WorldModel

    return isinstance(model.model, WorldModel)


def _names(model) -> list[str]:
    names = model.model.names
    if isinstance(names, dict):
        return [str(names[k]) for k in sorted(names)]
    return [str(n) for n in names]


def text_encoder_unavailable() -> str | None:
    """Why YOLO-World cannot embed new class names here (None when it can, offline)."""
    if importlib.util.find_spec("clip") is None:
        return "the 'clip' package is not installed"
    from ultralytics.utils import WEIGHTS_DIR

    weights = Path(WEIGHTS_DIR) / "clip" / (_CLIP_VARIANT.replace("/", "-") + ".pt")
    if not weights.is_file():
        return f"CLIP weights not found at {weights}"
    return None


class _WorldVocab:
    """Saves a YOLO-World model's vocabulary (text features + names) and sets/restores it."""

    def __init__(self, model):
        self.model = model
        wm = model.model
        self.saved = (wm.txt_feats.clone(), wm.model[-1].nc, _names(model))
        self.current: tuple[str, ...] | None = None  # None = the saved vocabulary
        self.unavailable: str | None = None

    def set(self, classes: tuple[str, ...]) -> str | None:
        """Switch to ``classes``; returns why that was impossible (None on success)."""
        if self.current == classes:
            return None
        if self.unavailable is None:
            self.unavailable = text_encoder_unavailable()
        if self.unavailable is not None:
            return self.unavailable
        try:
            self.model.model.set_classes(list(classes))
        except Exception as exc:  # noqa: BLE001 - any failure of the text encoder
            self.unavailable = f"set_classes failed: {type(exc).__name__}: {exc}"
            return self.unavailable
        self.model.model.names = list(classes)
        self.model.predictor = None
        self.current = classes
        return None

    def restore(self) -> None:
        if self.current is None:
            return
        wm = self.model.model
        feats, nc, names = self.saved
        wm.txt_feats = feats.clone()
        wm.model[-1].nc = nc
        wm.names = list(names)
        self.model.predictor = None
        self.current = None


# ----------------------------------------------------------------------------- helpers


def _norm(name: str) -> str:
    """Label key for matching model names to sample classes: case, '_' and '-' ignored."""
    return " ".join(str(name).replace("_", " ").replace("-", " ").lower().split())


def _read_frame(path: str):
    """Decoded RGB PIL image, or raises."""
    from PIL import Image, ImageOps

    with Image.open(path) as im:
        im = ImageOps.exif_transpose(im)
        im.load()
        return im.convert("RGB")


def box_iou(a: list[float], b: list[float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    if union <= 0.0:
        return 1.0 if list(a) == list(b) else 0.0
    return inter / union


def merge_detections(dets: list[dict], merge_iou: float) -> list[dict]:
    """Greedy per-label NMS across frames; returns the kept detections in output order.

    ``dets`` items have ``label``, ``score``, ``bbox``, ``frame``, ``frame_index``.
    """
    def rank(d):
        return (-d["score"], d["frame_index"], tuple(d["bbox"]), d["label"])

    kept: dict[str, list[dict]] = {}
    for det in sorted(dets, key=rank):
        same = kept.setdefault(det["label"], [])
        if any(box_iou(det["bbox"], k["bbox"]) >= merge_iou for k in same):
            continue
        same.append(det)
    return [d for label in sorted(kept) for d in sorted(kept[label], key=rank)]


def _rows(sample_id: str, kept: list[dict]) -> list[dict]:
    rows, counts = [], {}
    for det in kept:
        k = counts[det["label"]] = counts.get(det["label"], 0) + 1
        x1, y1, x2, y2 = det["bbox"]
        rows.append({
            "sample_id": sample_id,
            "object_id": f"{det['label']}#{k}",
            "label": det["label"],
            "category": None,
            "attributes": [],
            "frame": det["frame"],
            "bbox": [x1, y1, x2, y2],
            "x": (x1 + x2) / 2.0,
            "y": (y1 + y2) / 2.0,
            "z": None,
            "score": det["score"],
            "backend": BACKEND,
        })
    return rows


# ----------------------------------------------------------------------------- main


def detect_samples(
    samples: list[dict],
    classes_per_sample: list[list[str]],
    cfg: dict,
    progress: bool = True,
) -> tuple[list[dict], dict[str, list[str]]]:
    """Detect objects on every sample's frames.

    Args:
        samples: dicts with ``sample_id`` and ``frames`` (image paths, may be empty).
        classes_per_sample: open-vocabulary class names per sample (same order as
            ``samples``), e.g. ``["cookie", "basket", "table"]``; may be empty.
        cfg: the ``detect:`` section of params.yaml (see :func:`validate_config`).
        progress: show a tqdm bar over frames.

    Returns:
        ``(rows, problems)``: OBJECTS rows (dicts with exactly the OBJECTS columns) in sample
        order, and ``sample_id -> list of problem strings`` for every sample (empty list
        when nothing went wrong).
    """
    from tqdm.auto import tqdm

    if len(classes_per_sample) != len(samples):
        raise ValueError(f"classes_per_sample has {len(classes_per_sample)} entries for "
                         f"{len(samples)} samples")
    conf = validate_config(cfg)
    model = load_model(conf)
    world = _is_world(model)
    saved_names = _names(model)
    saved_norm = {_norm(n) for n in saved_names}

    problems, dets, wanted, groups = _vocabulary_groups(samples, classes_per_sample, world,
                                                        saved_norm)
    vocab = _WorldVocab(model) if world else None
    total = sum(len(samples[i]["frames"]) for idxs in groups.values() for i in idxs)
    bar = tqdm(total=total, unit="frame", desc="detect (ultralytics)", disable=not progress)
    runner = _FrameRunner(model, conf, samples, wanted, dets, problems, bar)

    saved_group = list(groups.get(None, []))
    for key in sorted(k for k in groups if k is not None):
        why = vocab.set(key)
        if why is None:
            runner.run_group(groups[key])
            continue
        for i in groups[key]:
            missing = sorted(c for n, c in wanted[i].items() if n not in saved_norm)
            problems[str(samples[i]["sample_id"])].append(
                f"classes not in the model's saved vocabulary and cannot be embedded offline "
                f"({why}): {', '.join(missing)}; detected with the saved vocabulary only")
        saved_group.extend(groups[key])
    if vocab is not None:
        vocab.restore()
    if not world and conf.filter_to_classes:
        for i in saved_group:
            if wanted[i] and not set(wanted[i]) & saved_norm:
                problems[str(samples[i]["sample_id"])].append(
                    f"none of the sample's {len(wanted[i])} classes is in the model's "
                    f"vocabulary ({len(saved_names)} names); no object can be detected")
    runner.run_group(sorted(saved_group))
    bar.close()

    rows: list[dict] = []
    for i, sample in enumerate(samples):
        rows.extend(_rows(str(sample["sample_id"]), merge_detections(dets[i], conf.merge_iou)))
    return rows, problems


def _vocabulary_groups(samples: list[dict], classes_per_sample: list[list[str]], world: bool,
                       saved_norm: set[str]) -> tuple[dict[str, list[str]], dict[int, list[dict]],
                                                      list[dict[str, str]],
                                                      dict[tuple[str, ...] | None, list[int]]]:
    """Per sample its (empty) problems and detections and its wanted classes (normalised ->
    the sample's spelling); samples with frames grouped by the vocabulary they are detected
    with (``None``: the model's saved one)."""
    problems: dict[str, list[str]] = {}
    dets: dict[int, list[dict]] = {}
    wanted: list[dict[str, str]] = []  # per sample: normalised class -> sample's spelling
    groups: dict[tuple[str, ...] | None, list[int]] = {}  # vocabulary -> sample indices
    for i, (sample, classes) in enumerate(zip(samples, classes_per_sample)):
        sid = str(sample["sample_id"])
        problems.setdefault(sid, [])
        dets[i] = []
        uniq = tuple(sorted({str(c).strip() for c in classes if str(c).strip()}))
        w: dict[str, str] = {}
        for c in uniq:
            w.setdefault(_norm(c), c)
        wanted.append(w)
        if not sample.get("frames"):
            problems[sid].append("no frames")
            continue
        key = None
        if world and uniq and not set(w) <= saved_norm:
            key = uniq  # needs set_classes
        groups.setdefault(key, []).append(i)
    return problems, dets, wanted, groups


class _FrameRunner:
    """Batched inference over samples' frames: decodes each frame (an unreadable one is a
    problem of its sample), predicts in batches of ``conf.batch_size`` and adds each result's
    detections (filtered to the sample's classes where configured) to ``dets``."""

    def __init__(self, model, conf: UltralyticsConfig, samples: list[dict],
                 wanted: list[dict[str, str]], dets: dict[int, list[dict]],
                 problems: dict[str, list[str]], bar):
        self.model = model
        self.conf = conf
        self.samples = samples
        self.wanted = wanted
        self.dets = dets
        self.problems = problems
        self.bar = bar

    def run_group(self, idxs: list[int]) -> None:
        batch: list[tuple[int, int, str, Any]] = []
        for i in idxs:
            sid = str(self.samples[i]["sample_id"])
            for j, frame in enumerate(self.samples[i]["frames"]):
                frame = str(frame)
                try:
                    image = _read_frame(frame)
                except Exception as exc:  # noqa: BLE001 - any decoding failure
                    self.problems[sid].append(f"frame {frame}: unreadable "
                                              f"({type(exc).__name__}: {exc})")
                    self.bar.update(1)
                    continue
                batch.append((i, j, frame, image))
                if len(batch) >= self.conf.batch_size:
                    self.predict(batch)
                    batch = []
        if batch:
            self.predict(batch)

    def predict(self, batch: list[tuple[int, int, str, Any]]) -> None:
        conf = self.conf
        results = self.model.predict(
            [b[3] for b in batch], batch=conf.batch_size, conf=conf.conf, iou=conf.iou,
            imgsz=conf.imgsz, device=conf.device, max_det=conf.max_det, verbose=False,
            stream=False, save=False,
        )
        for (i, j, frame, _), res in zip(batch, results):
            self.add(i, j, frame, res)
        self.bar.update(len(batch))

    def add(self, i: int, j: int, frame: str, res) -> None:
        if res.boxes is None or len(res.boxes) == 0:
            return
        names = res.names
        w = self.wanted[i]
        filt = self.conf.filter_to_classes and bool(w)
        xyxy = res.boxes.xyxy.cpu().double().tolist()
        scores = res.boxes.conf.cpu().double().tolist()
        cls = res.boxes.cls.cpu().int().tolist()
        for box, score, c in zip(xyxy, scores, cls):
            name = str(names[c])
            key = _norm(name)
            if filt and key not in w:
                continue
            self.dets[i].append({"label": w.get(key, name), "score": float(score),
                                 "bbox": [float(v) for v in box], "frame": frame,
                                 "frame_index": j})
