"""The default datasets: the synthetic training and test sessions, generated on first use and cached.

Nothing is committed: the pair is a deterministic function of the sensor parameters and a seed, so it is
generated the first time it is needed and cached under
``$XDG_CACHE_HOME/tactile-mw/datasets/<key>/{train,test}.npz`` (``~/.cache`` without XDG), where ``<key>``
hashes the parameters, the seed and the generator version. Files are written atomically, so concurrent
first uses cannot leave a half-written file.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from perception.dataset import TactileDataset, load_dataset, save_dataset
from perception.sensor import SensorParams, synthesize_pair
from tactile_mw.errors import DataError

DEFAULT_SEED = 0
#: Bumped whenever the generator's output changes for the same parameters, so stale caches are not reused.
GENERATOR_VERSION = 2


def cache_root() -> Path:
    """Where generated datasets are cached."""
    base = os.environ.get("XDG_CACHE_HOME")
    root = Path(base) if base else Path.home() / ".cache"
    return root / "tactile-mw" / "datasets"


def dataset_key(params: SensorParams, seed: int) -> str:
    payload = json.dumps(
        {"params": params.to_dict(), "seed": seed, "generator": GENERATOR_VERSION}, sort_keys=True
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def default_dataset_paths(
    *, params: SensorParams | None = None, seed: int = DEFAULT_SEED, cache_dir: Path | None = None
) -> tuple[Path, Path]:
    """Paths of the default (train, test) pair, generating and caching it if needed."""
    params = params if params is not None else SensorParams()
    folder = (cache_dir if cache_dir is not None else cache_root()) / dataset_key(params, seed)
    train_path, test_path = folder / "train.npz", folder / "test.npz"
    if not (train_path.is_file() and test_path.is_file()):
        train, test = synthesize_pair(params, seed=seed)
        save_dataset(train, train_path)
        save_dataset(test, test_path)
    return train_path, test_path


def load_default_datasets(
    *, params: SensorParams | None = None, seed: int = DEFAULT_SEED, cache_dir: Path | None = None
) -> tuple[TactileDataset, TactileDataset]:
    """The default (train, test) pair; a damaged cache entry is regenerated once."""
    train_path, test_path = default_dataset_paths(params=params, seed=seed, cache_dir=cache_dir)
    try:
        return load_dataset(train_path), load_dataset(test_path)
    except DataError:
        train_path.unlink(missing_ok=True)
        test_path.unlink(missing_ok=True)
        train_path, test_path = default_dataset_paths(params=params, seed=seed, cache_dir=cache_dir)
        return load_dataset(train_path), load_dataset(test_path)
