"""BOP datasets and a detector's predictions, read as ``conformal-pose evaluate --bop`` reads them.

``read_dataset`` takes a BOP dataset folder (``camera.json``, ``models*/models_info.json``,
``SPLIT/NNNNNN/scene_camera.json``, ``scene_gt.json`` and, when present, ``scene_gt_info.json``),
a keypoints file (obj_id strings mapped to ``[x, y, z]`` lists in mm, or one dataset of
``data/semantic_keypoints_3d_mm.json`` with ``keypoints_key``) and the predictions: JSON Lines, one
instance a line (``{"scene_id", "im_id", "obj_id", "keypoints_px": [[u, v], ...],
"covariances_px2": [[[a, b], [b, c]], ...]}`` and an optional ``"gt_index"``), or ``.npz`` with the
same names as arrays (``scene_id[P]``, ``im_id[P]``, ``obj_id[P]``, optional ``gt_index[P]`` with -1
for none, and ``keypoints_px[T,2]``, ``covariances_px2[T,2,2]``: the P instances' keypoints one
after the other, each instance as many as its object has).

The contract is the CLI's (docs/evaluation.md, "BOP datasets"): the same matching (gt_index, the
only instance, or nearest centroid, greedy), the same unmatched counts, the same seeded
calibration draw (so the same ``seed`` gives the same split as the CLI), metres inside (mm / 1000),
and the same errors, raised as ValueError naming the file and the line or key.
"""
import base64 as _base64
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any, Dict, List, NoReturn, Optional, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from . import _core

__all__ = ["BopInstances", "BopObject", "BopDataset", "read_dataset"]

_Path = Union[str, pathlib.Path]
_MASK64 = (1 << 64) - 1


@dataclass
class BopInstances:
    """M matched instances of one object (its calibration or its test part), in (scene, image, gt index) order."""
    scene_id: NDArray[np.int64]          #: [M]
    im_id: NDArray[np.int64]             #: [M]
    gt_index: NDArray[np.int64]          #: [M] place in the image's scene_gt list
    camera_K: NDArray[np.float64]        #: [M,3,3] px
    R_gt: NDArray[np.float64]            #: [M,3,3] object -> camera
    t_gt: NDArray[np.float64]            #: [M,3] m
    keypoints_gt_px: NDArray[np.float64]  #: [M,N,2] the keypoints projected at the annotated pose
    keypoints_px: NDArray[np.float64]     #: [M,N,2] the predicted means
    covariances_px2: NDArray[np.float64]  #: [M,N,2,2] the predicted covariances
    visib_fract: NDArray[np.float64]      #: [M] scene_gt_info's visible share, -1 where not given

    def __len__(self) -> int:
        """M, the number of instances."""
        return int(self.scene_id.shape[0])


@dataclass
class BopObject:
    """One predicted object: its keypoints, symmetries, calibration and test instances, and what went unmatched."""
    obj_id: int
    keypoints_3d_m: NDArray[np.float64]  #: [N,3] model frame, m
    #: [D,4,4] models_info's symmetries_discrete, translation in m (the identity not included)
    symmetries_discrete: NDArray[np.float64]
    #: models_info's symmetries_continuous as (axis [3], offset [3] m) pairs
    symmetries_continuous: List[Tuple[NDArray[np.float64], NDArray[np.float64]]]
    calibration: BopInstances
    test: BopInstances
    predictions_without_gt: int = 0  #: predictions of this object no ground truth matched
    gt_without_prediction: int = 0   #: ground-truth instances of this object no prediction matched

    def symmetry_group(self, max_step: float = 0.01) -> _core.SymmetryGroup:
        """The object's SymmetryGroup from models_info (the CLI's, with --symmetry on): pass it as
        ``symmetries``, and ``group.project_keypoints(...)`` as keypoints_gt."""
        continuous = np.array([np.concatenate([a, o]) for a, o in self.symmetries_continuous],
                              dtype=np.float64).reshape(-1, 2, 3)
        return _core.SymmetryGroup(self.symmetries_discrete, continuous, max_step)


@dataclass
class BopDataset:
    """What ``read_dataset`` read: one BopObject per object with a matched prediction, ascending obj_id."""
    objects: List[BopObject]
    image_size: Tuple[int, int]  #: (width, height) px, from camera.json
    #: objects whose every prediction went unmatched: obj_id -> that count
    unmatched_only: Dict[int, int]
    scenes: int = 0
    images: int = 0
    gt_instances: int = 0
    predictions: int = 0
    #: ground-truth instances of objects without any prediction (not evaluated)
    gt_of_unpredicted_objects: int = 0
    split_rule: str = ""  #: how calibration and test were chosen
    root: Optional[pathlib.Path] = None  #: the dataset folder read
    split: str = ""  #: the split read (its folder under root)

    def image_href(self, scene_id: int, im_id: int) -> str:
        """The image of (scene_id, im_id) as a data: URI for instance_svg's background, as the CLI's draw
        embeds it (SPLIT/NNNNNN/rgb/NNNNNN.png, .jpg or .jpeg, else gray/); "" when there is none."""
        if self.root is None:
            return ""
        for folder in ("rgb", "gray"):
            for ext, mime in ((".png", "image/png"), (".jpg", "image/jpeg"), (".jpeg", "image/jpeg")):
                path = self.root / self.split / f"{scene_id:06d}" / folder / f"{im_id:06d}{ext}"
                if path.is_file():
                    return f"data:{mime};base64," + _base64.b64encode(path.read_bytes()).decode("ascii")
        return ""


for _cls in (BopInstances, BopObject, BopDataset):  # the dataclasses' generated __init__, for help()
    getattr(_cls, "__init__").__doc__ = f"A {_cls.__name__} of the fields above; read_dataset builds them."


def _fail(where: str, what: str) -> NoReturn:
    raise ValueError(f"{where}: {what}")


def _read_json(path: pathlib.Path, what: str) -> Any:
    if not path.is_file():
        _fail(str(path), f"{what} is missing or not a regular file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        _fail(str(path), f"cannot read {what} ({e})")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        _fail(str(path), f"not valid JSON ({e})")


def _member(j: Any, key: str, where: str) -> Any:
    if not isinstance(j, dict):
        _fail(where, "expected an object")
    if key not in j:
        _fail(f"{where}.{key}", "missing")
    return j[key]


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(where, "expected a number")
    x = float(v)
    if not math.isfinite(x):
        _fail(where, "not finite")
    return x


def _integer(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        _fail(where, "expected an integer")
    if v < 0 or v > 2147483647:
        _fail(where, f"expected a non-negative 32-bit integer, got {v}")
    return int(v)


def _numbers(v: Any, where: str, size: int) -> List[float]:
    if not isinstance(v, list):
        _fail(where, "expected an array")
    if len(v) != size:
        _fail(where, f"expected {size} entries, got {len(v)}")
    return [_number(x, f"{where}[{i}]") for i, x in enumerate(v)]


def _id_key(key: str, where: str) -> int:
    if not key or len(key) > 9 or not key.isdigit() or not key.isascii():
        _fail(where, f'key "{key}" is not a non-negative integer id')
    return int(key)


def _image_size(root: pathlib.Path) -> Tuple[int, int]:
    path = root / "camera.json"
    if not path.exists():
        found = sorted(p for p in root.glob("camera_*.json"))
        if len(found) != 1:
            _fail(str(root), "no camera.json (the image size)" if not found
                  else "no camera.json and several camera_*.json: which camera is meant?")
        path = found[0]
    j = _read_json(path, "the camera file")
    w = _integer(_member(j, "width", str(path)), f"{path}.width")
    h = _integer(_member(j, "height", str(path)), f"{path}.height")
    if w < 2 or h < 2:
        _fail(str(path), "width and height must be at least 2")
    return w, h


def _models_info_path(root: pathlib.Path) -> pathlib.Path:
    if (root / "models" / "models_info.json").is_file():
        return root / "models" / "models_info.json"
    found = sorted(p / "models_info.json" for p in root.iterdir()
                   if p.is_dir() and p.name.startswith("models") and (p / "models_info.json").is_file())
    if not found:
        _fail(str(root), "no models*/models_info.json (the objects' symmetries)")
    return found[0]


def _is_rotation(R: NDArray[np.float64], tolerance: float) -> bool:
    return bool(np.all(np.isfinite(R)) and np.abs(R.T @ R - np.eye(3)).max() <= tolerance and np.linalg.det(R) > 0)


def _symmetries(info: Any, where: str) -> Tuple[NDArray[np.float64], List[Tuple[NDArray[np.float64], NDArray[np.float64]]]]:
    if not isinstance(info, dict):
        _fail(where, "expected an object")
    discrete = []
    for k, m in enumerate(info.get("symmetries_discrete", [])):
        w = f"{where}.symmetries_discrete[{k}]"
        M = np.array(_numbers(m, w, 16), dtype=np.float64).reshape(4, 4)
        M[:3, 3] /= 1000.0
        if not (M[3, 0] == 0.0 and M[3, 1] == 0.0 and M[3, 2] == 0.0 and M[3, 3] == 1.0):
            _fail(w, "the last row must be 0 0 0 1")
        if not _is_rotation(M[:3, :3], 1e-6):
            _fail(w, "the 3x3 part is not a rotation")
        discrete.append(M)
    continuous = []
    for k, c in enumerate(info.get("symmetries_continuous", [])):
        w = f"{where}.symmetries_continuous[{k}]"
        axis = np.array(_numbers(_member(c, "axis", w), f"{w}.axis", 3))
        offset = np.array(_numbers(_member(c, "offset", w), f"{w}.offset", 3)) / 1000.0
        if not np.linalg.norm(axis) > 0:
            _fail(f"{w}.axis", "is zero")
        continuous.append((axis, offset))
    return np.array(discrete, dtype=np.float64).reshape(-1, 4, 4), continuous


def _keypoints(path: pathlib.Path, key: Optional[str]) -> Dict[int, NDArray[np.float64]]:
    root = _read_json(path, "the keypoints file")
    where = str(path) if not key else f"{path}: {key}"
    j = _member(root, key, str(path)) if key else root
    if not isinstance(j, dict) or not j:
        _fail(where, "expected an object mapping obj_id strings to keypoint lists")
    out = {}
    for k, v in j.items():
        if not key and isinstance(v, dict):
            _fail(str(path), f'key "{k}" holds an object, not a keypoint list: name the dataset with --keypoints-key '
                             f"(e.g. {k})")
        if not key and isinstance(v, str):
            continue  # a "description" or "source" note
        obj = _id_key(k, where)
        w = f"{where}.{k}" if key else f"{path}: {k}"
        if not isinstance(v, list):
            _fail(w, "expected an array")
        if len(v) < 4:
            _fail(w, "at least 4 keypoints are needed for a pose")
        out[obj] = np.array([_numbers(p, f"{w}[{n}]", 3) for n, p in enumerate(v)], dtype=np.float64) / 1000.0
    if not out:
        _fail(where, "no keypoint lists (obj_id -> [[x, y, z], ...] mm)")
    return out


def _check_camera(K: NDArray[np.float64], where: str) -> None:
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        _fail(where, "not a camera: camera_K must be upper triangular with K(2,2) = 1")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        _fail(where, "not a camera: camera focal lengths must be positive and finite")


@dataclass
class _Gt:
    obj_id: int
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    visib_fract: float = -1.0


def _read_scene(folder: pathlib.Path, scene: int, tolerance: float,
                scenes: Dict[Tuple[int, int], Tuple[NDArray[np.float64], List[_Gt]]]) -> None:
    cam_path, gt_path, info_path = folder / "scene_camera.json", folder / "scene_gt.json", folder / "scene_gt_info.json"
    cam = _read_json(cam_path, "scene_camera.json")
    gt = _read_json(gt_path, "scene_gt.json")
    if not isinstance(cam, dict):
        _fail(str(cam_path), "expected an object keyed by im_id")
    if not isinstance(gt, dict):
        _fail(str(gt_path), "expected an object keyed by im_id")
    cameras = {}
    for k, v in cam.items():
        where = f'{cam_path}: "{k}"'
        im = _id_key(k, str(cam_path))
        K = np.array(_numbers(_member(v, "cam_K", where), f"{where}.cam_K", 9), dtype=np.float64).reshape(3, 3)
        _check_camera(K, f"{where}.cam_K")
        cameras[im] = K
    for k, v in gt.items():
        where = f'{gt_path}: "{k}"'
        im = _id_key(k, str(gt_path))
        if im not in cameras:
            _fail(where, f"image {k} has no cam_K in {cam_path}")
        if not isinstance(v, list):
            _fail(where, "expected an array")
        items = []
        for i, g in enumerate(v):
            wi = f"{where}[{i}]"
            obj = _integer(_member(g, "obj_id", wi), f"{wi}.obj_id")
            R = np.array(_numbers(_member(g, "cam_R_m2c", wi), f"{wi}.cam_R_m2c", 9), dtype=np.float64).reshape(3, 3)
            t = np.array(_numbers(_member(g, "cam_t_m2c", wi), f"{wi}.cam_t_m2c", 3), dtype=np.float64) / 1000.0
            if not _is_rotation(R, tolerance):
                _fail(f"{wi}.cam_R_m2c", f"not a rotation (orthonormality error {np.abs(R.T @ R - np.eye(3)).max():g}, "
                                         f"determinant {np.linalg.det(R):g})")
            items.append(_Gt(obj, R, t))
        scenes[(scene, im)] = (cameras[im], items)
    if not info_path.exists():
        return
    info = _read_json(info_path, "scene_gt_info.json")
    if not isinstance(info, dict):
        _fail(str(info_path), "expected an object keyed by im_id")
    for k, v in info.items():
        where = f'{info_path}: "{k}"'
        key = (scene, _id_key(k, str(info_path)))
        if key not in scenes:
            _fail(where, f"image {k} is not in {gt_path}")
        items = scenes[key][1]
        if not isinstance(v, list) or len(v) != len(items):
            _fail(where, f"expected an array of {len(items)} entries")
        for i, e in enumerate(v):
            if not isinstance(e, dict):
                _fail(f"{where}[{i}]", "expected an object")
            if "visib_fract" in e:
                f = _number(e["visib_fract"], f"{where}[{i}].visib_fract")
                if not 0.0 <= f <= 1.0:
                    _fail(f"{where}[{i}].visib_fract", "must lie in [0, 1]")
                items[i].visib_fract = f


@dataclass
class _Prediction:
    scene_id: int
    im_id: int
    obj_id: int
    gt_index: Optional[int]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]
    line: int


def _check_gaussians(means: NDArray[np.float64], covs: NDArray[np.float64], where: str) -> None:
    for n in range(means.shape[0]):
        S = covs[n]
        w = f"{where}.covariances_px2[{n}]"
        if not np.all(np.isfinite(S)):
            _fail(w, "keypoint covariance has a non-finite entry")
        if S[0, 1] != S[1, 0]:
            _fail(w, "not symmetric")
        if not (S[0, 0] > 0 and S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0] > 0):
            _fail(w, "keypoint covariance is not positive definite")
        if not np.all(np.isfinite(means[n])):
            _fail(f"{where}.keypoints_px[{n}]", "not finite")


def _predictions_jsonl(path: pathlib.Path, points: Dict[int, NDArray[np.float64]],
                       keypoints_file: str) -> List[_Prediction]:
    if not path.is_file():
        _fail(str(path), "the predictions file is missing or not a regular file")
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    out = []
    for number, raw in enumerate(lines, 1):
        last = number == len(lines)
        s = raw[:-1] if raw.endswith("\r") else raw
        if not s.strip(" \t"):
            continue
        where = f"{path}:{number}"
        try:
            j = json.loads(s)
        except json.JSONDecodeError as e:
            _fail(where, f"the last line is truncated or not valid JSON ({e})" if last else f"not valid JSON ({e})")
        scene = _integer(_member(j, "scene_id", where), f"{where}.scene_id")
        im = _integer(_member(j, "im_id", where), f"{where}.im_id")
        obj = _integer(_member(j, "obj_id", where), f"{where}.obj_id")
        gt_index = _integer(j["gt_index"], f"{where}.gt_index") if isinstance(j, dict) and "gt_index" in j else None
        if obj not in points:
            _fail(f"{where}.obj_id", f"object {obj} has no keypoints in {keypoints_file}")
        N = points[obj].shape[0]
        means_j = _member(j, "keypoints_px", where)
        covs_j = _member(j, "covariances_px2", where)
        if not isinstance(means_j, list):
            _fail(f"{where}.keypoints_px", "expected an array")
        if not isinstance(covs_j, list):
            _fail(f"{where}.covariances_px2", "expected an array")
        if len(means_j) != N:
            _fail(f"{where}.keypoints_px", f"{len(means_j)} keypoints, but object {obj} has {N}")
        if len(covs_j) != N:
            _fail(f"{where}.covariances_px2", f"{len(covs_j)} covariances, but object {obj} has {N}")
        means = np.array([_numbers(m, f"{where}.keypoints_px[{n}]", 2) for n, m in enumerate(means_j)])
        covs = np.empty((N, 2, 2))
        for n, c in enumerate(covs_j):
            w = f"{where}.covariances_px2[{n}]"
            if not isinstance(c, list) or len(c) != 2:
                _fail(w, "expected 2 entries")
            covs[n, 0] = _numbers(c[0], f"{w}[0]", 2)
            covs[n, 1] = _numbers(c[1], f"{w}[1]", 2)
        _check_gaussians(means, covs, where)
        out.append(_Prediction(scene, im, obj, gt_index, means, covs, number))
    return out


def _predictions_npz(path: pathlib.Path, points: Dict[int, NDArray[np.float64]],
                     keypoints_file: str) -> List[_Prediction]:
    if not path.is_file():
        _fail(str(path), "the predictions file is missing or not a regular file")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        _fail(str(path), f"not a readable .npz ({e})")
    with z:
        for k in ("scene_id", "im_id", "obj_id", "keypoints_px", "covariances_px2"):
            if k not in z.files:
                _fail(f"{path}: {k}", "missing")
        ids = {k: np.asarray(z[k]) for k in ("scene_id", "im_id", "obj_id")}
        P = ids["scene_id"].shape[0]
        gt = np.asarray(z["gt_index"]) if "gt_index" in z.files else np.full(P, -1)
        for k, a in list(ids.items()) + [("gt_index", gt)]:
            if a.shape != (P,) or not np.issubdtype(a.dtype, np.integer):
                _fail(f"{path}: {k}", f"expected an integer array of shape ({P},), got {a.dtype} {a.shape}")
        means_all = np.asarray(z["keypoints_px"], dtype=np.float64)
        covs_all = np.asarray(z["covariances_px2"], dtype=np.float64)
    if means_all.ndim != 2 or means_all.shape[1] != 2:
        _fail(f"{path}: keypoints_px", f"expected shape [T,2], got {means_all.shape}")
    if covs_all.shape != (means_all.shape[0], 2, 2):
        _fail(f"{path}: covariances_px2", f"expected shape [{means_all.shape[0]},2,2], got {covs_all.shape}")
    out, row = [], 0
    for i in range(P):
        where = f"{path}: instance {i}"
        obj = int(ids["obj_id"][i])
        if obj not in points:
            _fail(f"{where}.obj_id", f"object {obj} has no keypoints in {keypoints_file}")
        N = points[obj].shape[0]
        if row + N > means_all.shape[0]:
            _fail(f"{path}: keypoints_px", f"{means_all.shape[0]} rows, fewer than the instances' objects need")
        means, covs = means_all[row:row + N], covs_all[row:row + N]
        row += N
        _check_gaussians(means, covs, where)
        g = int(gt[i])
        out.append(_Prediction(int(ids["scene_id"][i]), int(ids["im_id"][i]), obj, None if g < 0 else g, means, covs,
                               i + 1))
    if row != means_all.shape[0]:
        _fail(f"{path}: keypoints_px", f"{means_all.shape[0]} rows, but the instances' objects have {row}")
    return out


def _project(K: NDArray[np.float64], R: NDArray[np.float64], t: NDArray[np.float64], pts: NDArray[np.float64],
             what: str) -> NDArray[np.float64]:
    p = pts @ R.T + t
    if not np.all(p[:, 2] > 0):
        n = int(np.argmax(~(p[:, 2] > 0)))
        _fail(what, f"keypoint {n} is behind the camera at the annotated pose")
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=1)


# The calibration draw: the CLI's, bit for bit (examples/evaluation/bop_reader.hpp): std::mt19937_64's
# raw output (fixed by the C++ standard), seeded by splitmix64 over (seed, "BOP", obj_id).

def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
    return x ^ (x >> 31)


def _derive_seed(seed: int, a: int, b: int = 0, c: int = 0, d: int = 0) -> int:
    h = _splitmix64(seed & _MASK64)
    for part in (a, b, c, d):
        h = _splitmix64(h ^ part)
    return h


class _Mt19937_64:
    """The 64-bit Mersenne Twister of the C++ standard ([rand.predef]: mt19937_64)."""

    def __init__(self, seed: int) -> None:
        self.mt = [seed & _MASK64]
        for i in range(1, 312):
            prev = self.mt[-1]
            self.mt.append((6364136223846793005 * (prev ^ (prev >> 62)) + i) & _MASK64)
        self.i = 312

    def __call__(self) -> int:
        if self.i >= 312:
            mt, upper, lower = self.mt, 0xFFFFFFFF80000000, 0x7FFFFFFF
            for k in range(312):
                x = (mt[k] & upper) | (mt[(k + 1) % 312] & lower)
                mt[k] = mt[(k + 156) % 312] ^ (x >> 1) ^ (0xB5026F5AA96619E9 if x & 1 else 0)
            self.i = 0
        y = self.mt[self.i]
        self.i += 1
        y ^= (y >> 29) & 0x5555555555555555
        y ^= (y << 17) & 0x71D67FFFEDA60000
        y ^= (y << 37) & 0xFFF7EEE000000000
        return (y ^ (y >> 43)) & _MASK64

    def index(self, n: int) -> int:
        """Uniform in [0, n) by rejection of the incomplete last block, as PortableRandom::index."""
        limit = _MASK64 - (_MASK64 % n)
        while True:
            x = self()
            if x < limit:
                return x % n


def _calibration_mask(count: int, fraction: float, seed: int, obj_id: int) -> NDArray[np.bool_]:
    order = list(range(count))
    rng = _Mt19937_64(_derive_seed(seed, 0x424F50, obj_id))
    for i in range(count, 1, -1):
        j = rng.index(i)
        order[i - 1], order[j] = order[j], order[i - 1]
    k = int(math.floor(fraction * count + 0.5))  # llround of a non-negative value
    mask = np.zeros(count, dtype=bool)
    mask[order[:k]] = True
    return mask


def read_dataset(dataset: _Path, keypoints: _Path, predictions: _Path, *, split: str = "test",
                 keypoints_key: Optional[str] = None, calibration_fraction: float = 0.2,
                 calibration_scenes: Union[List[int], Tuple[int, ...], None] = None, seed: int = 1,
                 rotation_tolerance: float = 1e-5) -> BopDataset:
    """Reads a BOP dataset and the predictions (JSON Lines, or .npz); see the module's docstring.

    calibration_scenes: these scenes calibrate, all others test; otherwise a seeded draw of
    round(calibration_fraction * n) of each object's matched instances calibrates (the CLI's draw
    for the same seed). Raises ValueError naming the file and the line or key of the first error."""
    root, kp_path, pred_path = pathlib.Path(dataset), pathlib.Path(keypoints), pathlib.Path(predictions)
    cal_scenes = [int(s) for s in calibration_scenes] if calibration_scenes is not None else []
    if calibration_scenes is not None and not cal_scenes:
        _fail("calibration_scenes", "empty")
    if not cal_scenes and not 0.0 < calibration_fraction < 1.0:
        _fail("calibration_fraction", "must lie in (0, 1)")
    if seed < 0:
        _fail("seed", "must be a non-negative integer")
    if not root.is_dir():
        _fail(str(root), "not a directory (the BOP dataset)")
    split_dir = root / split
    if not split_dir.is_dir():
        _fail(str(split_dir), "no such split folder")
    size = _image_size(root)
    info_path = _models_info_path(root)
    models = _read_json(info_path, "models_info.json")
    if not isinstance(models, dict):
        _fail(str(info_path), "expected an object keyed by obj_id")
    points = _keypoints(kp_path, keypoints_key)

    scene_dirs = sorted((int(p.name), p) for p in split_dir.iterdir()
                        if p.is_dir() and len(p.name) == 6 and p.name.isdigit() and p.name.isascii())
    if not scene_dirs:
        _fail(str(split_dir), "no scene folders (NNNNNN)")
    scenes: Dict[Tuple[int, int], Tuple[NDArray[np.float64], List[_Gt]]] = {}
    for sid, folder in scene_dirs:
        _read_scene(folder, sid, rotation_tolerance, scenes)
    for s in cal_scenes:
        if s not in [sid for sid, _ in scene_dirs]:
            _fail("--calibration-scenes", f"scene {s} is not in {split_dir}")
    reader = _predictions_npz if pred_path.suffix == ".npz" else _predictions_jsonl
    preds = reader(pred_path, points, str(kp_path))

    seen: Dict[Tuple[int, int, int, int], int] = {}
    for p in preds:
        key = (p.scene_id, p.im_id, p.obj_id, -1 if p.gt_index is None else p.gt_index)
        if p.gt_index is not None and key in seen:
            _fail(f"{pred_path}:{p.line}", f"duplicate prediction: scene {p.scene_id} image {p.im_id} obj {p.obj_id} "
                                           f"gt_index {p.gt_index} already on line {seen[key]}")
        seen.setdefault(key, p.line)

    groups: Dict[Tuple[int, int, int], List[_Prediction]] = {}
    for p in preds:
        groups.setdefault((p.scene_id, p.im_id, p.obj_id), []).append(p)
    matched: Dict[int, List[Tuple[int, int, int, _Prediction]]] = {}
    unmatched_pred: Dict[int, int] = {p.obj_id: 0 for p in preds}
    taken = set()
    for (sid, im, obj), group in sorted(groups.items()):
        image = scenes.get((sid, im))
        candidates = [i for i, g in enumerate(image[1]) if g.obj_id == obj] if image else []
        free = []
        for p in group:
            if p.gt_index is None:
                free.append(p)
                continue
            where = f"{pred_path}:{p.line}.gt_index"
            if image is None:
                _fail(where, f"scene {sid} image {im} is not in {split_dir}")
            if p.gt_index not in candidates:
                _fail(where, f"{p.gt_index} is not an instance of obj {obj} in scene {sid} image {im}")
            matched.setdefault(obj, []).append((sid, im, p.gt_index, p))
            taken.add((sid, im, p.gt_index))
        if not free:
            continue
        open_ = [c for c in candidates if (sid, im, c) not in taken]
        if len(free) > max(1, len(open_)):
            _fail(f"{pred_path}:{free[-1].line}",
                  f"duplicate prediction: scene {sid} image {im} obj {obj} has {len(open_)} unclaimed instance(s) and "
                  f"{len(free)} predictions without gt_index (the first on line {free[0].line})")
        pairs = []
        for a, p in enumerate(free):
            for c in open_:
                assert image is not None
                K, items = image
                x = _project(K, items[c].R, items[c].t, points[obj], f"scene {sid} image {im} obj {obj} instance {c}")
                pairs.append((float(np.linalg.norm(p.means.mean(axis=0) - x.mean(axis=0))), a, c))
        pairs.sort()
        used = [False] * len(free)
        for _, a, c in pairs:
            if used[a] or (sid, im, c) in taken:
                continue
            used[a] = True
            taken.add((sid, im, c))
            matched.setdefault(obj, []).append((sid, im, c, free[a]))
        unmatched_pred[obj] += used.count(False)

    d = BopDataset(objects=[], image_size=size, unmatched_only={}, scenes=len(scene_dirs), images=len(scenes),
                   predictions=len(preds), root=root, split=split)
    unmatched_gt: Dict[int, int] = {o: 0 for o in unmatched_pred}
    for (sid, im), (_, items) in sorted(scenes.items()):
        for i, g in enumerate(items):
            d.gt_instances += 1
            if g.obj_id not in unmatched_pred:
                d.gt_of_unpredicted_objects += 1
            elif (sid, im, i) not in taken:
                unmatched_gt[g.obj_id] += 1
    if cal_scenes:
        d.split_rule = "scenes " + ",".join(str(s) for s in cal_scenes) + " for calibration, the other scenes for test"
    else:
        d.split_rule = (f"per object, a seeded draw (seed {seed}) of {calibration_fraction * 100:g} % of the matched "
                        "instances for calibration, the rest for test")

    for obj in sorted(matched):
        ms = sorted(matched[obj], key=lambda m: m[:3])
        if str(obj) not in models:
            _fail(str(info_path), f"object {obj} (predicted) has no entry")
        discrete, continuous = _symmetries(models[str(obj)], f'{info_path}: "{obj}"')
        rows = []
        for sid, im, c, p in ms:
            K, items = scenes[(sid, im)]
            g = items[c]
            x = _project(K, g.R, g.t, points[obj], f"scene {sid} image {im} obj {obj} instance {c}")
            rows.append((sid, im, c, K, g.R, g.t, x, p.means, p.covs, g.visib_fract))
        if cal_scenes:
            mask = np.array([r[0] in cal_scenes for r in rows], dtype=bool)
        else:
            mask = _calibration_mask(len(rows), calibration_fraction, seed, obj)

        def part(sel: NDArray[np.bool_]) -> BopInstances:
            chosen = [r for r, s in zip(rows, sel) if s]
            N = points[obj].shape[0]

            def stack(k: int, shape: Tuple[int, ...]) -> NDArray[np.float64]:
                return np.array([r[k] for r in chosen], dtype=np.float64).reshape((len(chosen),) + shape)

            return BopInstances(
                scene_id=np.array([r[0] for r in chosen], dtype=np.int64),
                im_id=np.array([r[1] for r in chosen], dtype=np.int64),
                gt_index=np.array([r[2] for r in chosen], dtype=np.int64),
                camera_K=stack(3, (3, 3)), R_gt=stack(4, (3, 3)), t_gt=stack(5, (3,)),
                keypoints_gt_px=stack(6, (N, 2)), keypoints_px=stack(7, (N, 2)), covariances_px2=stack(8, (N, 2, 2)),
                visib_fract=np.array([r[9] for r in chosen], dtype=np.float64))

        d.objects.append(BopObject(obj_id=obj, keypoints_3d_m=points[obj], symmetries_discrete=discrete,
                                   symmetries_continuous=continuous, calibration=part(mask), test=part(~mask),
                                   predictions_without_gt=unmatched_pred[obj], gt_without_prediction=unmatched_gt[obj]))
    d.unmatched_only = {o: n for o, n in sorted(unmatched_pred.items()) if o not in matched}
    return d
