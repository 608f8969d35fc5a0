"""Read PyTorch ``.pth`` state dicts without torch, through a restricted unpickler.

A pickle is a program, so only the few globals a tensor state dict needs are allowed; anything else is refused
with :class:`UnsafePickleError`. Both of torch's formats are read: the zip format (``archive/data.pkl`` plus one raw
file per storage) and the legacy format (a sequence of pickles followed by the raw storages).
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from pathlib import Path

import numpy as np

_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}
_LEGACY_MAGIC = 0x1950A86A20F9469CFC6C


class UnsafePickleError(pickle.UnpicklingError):
    """The pickle asked for a global that a tensor state dict never needs."""


class _StorageType:
    def __init__(self, name: str):
        self.dtype = np.dtype(_DTYPES[name])


def _strided_copy(arr: np.ndarray, offset, size, stride, *_args) -> np.ndarray:
    """The tensor ``arr[offset + sum(i * stride)]`` for every index below ``size``, checked to lie inside ``arr``: a
    crafted file must not make numpy read memory outside the storage."""
    ints = lambda v: isinstance(v, int) and not isinstance(v, bool)
    if not (
        isinstance(arr, np.ndarray)
        and ints(offset)
        and isinstance(size, tuple)
        and isinstance(stride, tuple)
        and len(size) == len(stride)
        and all(map(ints, size + stride))
    ):
        raise pickle.UnpicklingError("malformed tensor description")
    if offset < 0 or any(n < 0 for n in size) or any(st < 0 for st in stride):
        raise pickle.UnpicklingError("negative tensor offset, size or stride")
    last = offset + sum((n - 1) * st for n, st in zip(size, stride)) if all(size) else offset - 1
    if last >= len(arr):
        raise pickle.UnpicklingError(f"tensor reaches element {max(last, offset)} of a storage of {len(arr)}")
    if len(size) == 0:
        return np.array(arr[offset])
    itemsize = arr.dtype.itemsize
    view = np.lib.stride_tricks.as_strided(arr[offset:], shape=tuple(size), strides=tuple(s * itemsize for s in stride))
    return np.array(view)


def _rebuild_parameter(data, *_args):
    return data


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, load_storage):
        super().__init__(file)
        self._load_storage = load_storage

    def find_class(self, module: str, name: str):
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "torch._utils" and name == "_rebuild_parameter":
            return _rebuild_parameter
        if module == "torch" and name in _DTYPES:
            return _StorageType(name)
        raise UnsafePickleError(f"refusing to load global {module}.{name}: not part of a tensor state dict")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and pid and pid[0] == "storage"):
            raise UnsafePickleError(f"unexpected persistent id {pid!r}")
        storage_type, key = pid[1], str(pid[2])
        if not isinstance(storage_type, _StorageType):
            raise UnsafePickleError(f"unexpected storage type {storage_type!r}")
        return self._load_storage(key, storage_type.dtype)


def _load_zip(path: Path) -> dict:
    with zipfile.ZipFile(path) as zf:
        pkl = next((n for n in zf.namelist() if n.endswith("data.pkl")), None)
        if pkl is None:
            raise pickle.UnpicklingError("zip has no data.pkl")
        prefix = pkl[: -len("data.pkl")]
        cache: dict = {}

        def load_storage(key, dtype):
            if key not in cache:
                cache[key] = np.frombuffer(zf.read(f"{prefix}data/{key}"), dtype=dtype)
            return cache[key]

        return _RestrictedUnpickler(io.BytesIO(zf.read(pkl)), load_storage).load()


def _load_legacy(path: Path) -> dict:
    with open(path, "rb") as f:
        safe = lambda: _RestrictedUnpickler(f, None).load()  # noqa: E731 - header pickles hold plain data
        if safe() != _LEGACY_MAGIC:
            raise pickle.UnpicklingError("not a torch file (bad magic number)")
        safe()  # protocol version
        safe()  # system info
        wanted: dict[str, np.dtype] = {}

        def load_storage(key, dtype):
            wanted[key] = dtype
            return _Deferred(key)

        result = _RestrictedUnpickler(f, load_storage).load()
        keys = safe()
        storages = {}
        for key in keys:
            n = int(np.frombuffer(f.read(8), dtype="<i8")[0])
            dtype = wanted[key]
            storages[key] = np.frombuffer(f.read(n * dtype.itemsize), dtype=dtype)
    return _resolve(result, storages)


class _Deferred:
    """A legacy storage whose bytes come after the pickle; tensors built on it are resolved afterwards."""

    def __init__(self, key):
        self.key = key


def _resolve(obj, storages):
    if isinstance(obj, dict):
        return type(obj)((k, _resolve(v, storages)) for k, v in obj.items())
    if isinstance(obj, _LazyTensor):
        return _strided_copy(storages[obj.storage.key], *obj.args)
    return obj


class _LazyTensor:
    def __init__(self, storage, args):
        self.storage, self.args = storage, args


def _rebuild_tensor(storage, *args):
    """torch._utils._rebuild_tensor_v2: a copy now (zip format) or once the storages are read (legacy)."""
    if isinstance(storage, _Deferred):
        return _LazyTensor(storage, args)
    return _strided_copy(storage, *args)


def load_state_dict(path: str | Path) -> dict[str, np.ndarray]:
    """All tensors of a torch state dict file as numpy arrays (zip or legacy format)."""
    path = Path(path)
    try:
        result = _load_zip(path) if zipfile.is_zipfile(path) else _load_legacy(path)
    except pickle.UnpicklingError:
        raise
    except Exception as e:  # a damaged file can fail anywhere (zip, zlib, pickle opcodes, numpy): all one error
        raise pickle.UnpicklingError(f"not a readable torch file ({e.__class__.__name__}: {str(e)[:80]})") from None
    if not isinstance(result, dict):
        raise pickle.UnpicklingError(f"expected a state dict, got {type(result).__name__}")
    return dict(result)
