"""Writers of PyTorch's two ``.pth`` formats, without torch, so the tests can build small files in exactly the
structure torch (and torchvision's ``vgg19-dcbb9e9d.pth``) uses: GLOBAL opcodes for ``torch._utils`` and
``torch.FloatStorage``, persistent ids ``('storage', type, key, location, numel)`` and raw little-endian storages."""

from __future__ import annotations

import collections
import io
import pickle
import struct
import sys
import types
import zipfile

import numpy as np


def _fake_torch():
    torch = types.ModuleType("torch")
    utils = types.ModuleType("torch._utils")

    def _rebuild_tensor_v2(*a):  # never called: only its name is pickled
        raise AssertionError

    _rebuild_tensor_v2.__module__, _rebuild_tensor_v2.__qualname__ = "torch._utils", "_rebuild_tensor_v2"
    utils._rebuild_tensor_v2 = _rebuild_tensor_v2

    class FloatStorage:
        pass

    FloatStorage.__module__, FloatStorage.__qualname__ = "torch", "FloatStorage"
    torch.FloatStorage, torch._utils = FloatStorage, utils
    return torch, utils


class _Tensor:
    def __init__(self, key, arr, rebuild):
        self.key, self.arr, self.rebuild = key, arr, rebuild

    def __reduce__(self):
        stride = tuple(s // self.arr.itemsize for s in self.arr.strides)
        return self.rebuild, (
            _Storage(self.key, self.arr.size),
            0,
            self.arr.shape,
            stride,
            False,
            collections.OrderedDict(),
        )


class _Storage:
    def __init__(self, key, numel):
        self.key, self.numel = key, numel


def _pickle_state_dict(sd: dict[str, np.ndarray], legacy: bool) -> tuple[bytes, list[str]]:
    torch, utils = _fake_torch()
    saved = {k: sys.modules.get(k) for k in ("torch", "torch._utils")}
    sys.modules["torch"], sys.modules["torch._utils"] = torch, utils
    try:
        buf = io.BytesIO()

        class P(pickle.Pickler):
            def persistent_id(self, obj):
                if isinstance(obj, _Storage):
                    base = ("storage", torch.FloatStorage, obj.key, "cpu", obj.numel)
                    return base + (None,) if legacy else base
                return None

        tensors = collections.OrderedDict(
            (name, _Tensor(str(i), np.ascontiguousarray(a, np.float32), utils._rebuild_tensor_v2))
            for i, (name, a) in enumerate(sd.items())
        )
        P(buf, protocol=2).dump(tensors)
        return buf.getvalue(), list(tensors)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def write_zip(path, sd: dict[str, np.ndarray]) -> None:
    data, names = _pickle_state_dict(sd, legacy=False)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("archive/data.pkl", data)
        zf.writestr("archive/version", "3\n")
        for i, name in enumerate(names):
            zf.writestr(f"archive/data/{i}", np.ascontiguousarray(sd[name], "<f4").tobytes())


def write_legacy(path, sd: dict[str, np.ndarray]) -> None:
    data, names = _pickle_state_dict(sd, legacy=True)
    with open(path, "wb") as f:
        for header in (0x1950A86A20F9469CFC6C, 1001, {"protocol_version": 1001, "little_endian": True}):
            pickle.dump(header, f, protocol=2)
        f.write(data)
        pickle.dump([str(i) for i in range(len(names))], f, protocol=2)
        for name in names:
            arr = np.ascontiguousarray(sd[name], "<f4")
            f.write(struct.pack("<q", arr.size))
            f.write(arr.tobytes())
