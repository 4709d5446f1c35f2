"""Reading the pickled object arrays in published datasets (TARGO mesh_pose_dict, GIGA mesh_pose_list)
without running what a pickle may name.

`np.load(allow_pickle=True)` unpickles anything, and a pickle can call any function on load. Here the .npy
member is parsed with numpy's header reader and its pickle is loaded by an Unpickler that resolves only the
globals numpy needs to rebuild arrays and scalars; dicts, tuples, lists, strings and numbers need no globals.
Anything else is refused before it is called.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import numpy as np

from targo.core.errors import TargoError

ALLOWED_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
}


class UnsafePickleError(TargoError):
    """A pickle that names something other than numpy's array rebuilders, or holds other than plain data."""


class _PlainDataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED_GLOBALS:
            raise UnsafePickleError(f"refused to unpickle {module}.{name}: only plain data is allowed")
        return super().find_class(module, name)


MAX_ITEMS = 1_000_000  # values a plain-data check visits at most: bounded work on any file from outside
MAX_MEMBER_BYTES = 64 << 20  # an object array's pickle, uncompressed


def _check_plain(obj, where: str) -> None:
    """Plain data only, nested at most 8 deep; each container is visited once (a pickle can share one list
    many times: 2.4 KB of shared references would otherwise be 200^5 visits) and at most MAX_ITEMS values."""
    seen: set[int] = set()
    budget = [MAX_ITEMS]

    def visit(o, depth: int) -> None:
        budget[0] -= 1
        if budget[0] < 0:
            raise UnsafePickleError(f"{where}: more than {MAX_ITEMS:,} values, not a mesh pose dict")
        if depth > 8:
            raise UnsafePickleError(f"{where}: nested too deeply for plain data")
        if isinstance(o, (str, bytes, int, float, bool, type(None), np.generic)):
            return
        if isinstance(o, (np.ndarray, tuple, list, dict)):
            if id(o) in seen:
                return
            seen.add(id(o))
        if isinstance(o, np.ndarray):
            if o.dtype.hasobject:
                for v in o.ravel():
                    visit(v, depth + 1)
            return
        if isinstance(o, (tuple, list)):
            for v in o:
                visit(v, depth + 1)
            return
        if isinstance(o, dict):
            for k, v in o.items():
                visit(k, depth + 1)
                visit(v, depth + 1)
            return
        raise UnsafePickleError(f"{where}: holds a {type(o).__name__}, not plain data")

    visit(obj, 0)


def load_npz_member(path: str | Path, key: str):
    """One array of an .npz file; object arrays are unpickled with only numpy's array rebuilders allowed."""
    path = Path(path)
    member = f"{key}.npy"
    try:
        with zipfile.ZipFile(path) as z:
            if member not in z.namelist():
                raise TargoError(f"{path}: no {key!r} array (has {', '.join(n[:-4] for n in z.namelist())})")
            if z.getinfo(member).file_size > MAX_MEMBER_BYTES:
                raise TargoError(
                    f"{path}: {key!r} is {z.getinfo(member).file_size:,} bytes uncompressed, more "
                    f"than a mesh pose dict holds ({MAX_MEMBER_BYTES:,} at most)"
                )
            with z.open(member) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
                if not dtype.hasobject:
                    data = np.frombuffer(f.read(), dtype=dtype, count=int(np.prod(shape)))
                    return data.reshape(shape, order="F" if fortran else "C").copy()
                try:
                    obj = _PlainDataUnpickler(f).load()
                except UnsafePickleError as e:
                    raise UnsafePickleError(f"{path}: {e}") from None
                except Exception as e:  # a truncated or garbled pickle
                    raise TargoError(f"{path}: {key!r} cannot be read: {e}") from None
    except (zipfile.BadZipFile, OSError, ValueError) as e:
        raise TargoError(f"{path} is not a readable .npz file: {e}") from None
    _check_plain(obj, str(path))
    return obj


def load_mesh_pose_dict(path: str | Path) -> dict[int, tuple[str, float, np.ndarray]]:
    """A TARGO mesh_pose_dict (0-d object array wrapping {uid: (mesh path, scale, 4x4 pose)}) or a GIGA
    mesh_pose_list (object array of such tuples, keyed here by position)."""
    obj = load_npz_member(path, "pc")
    if isinstance(obj, np.ndarray) and obj.dtype.hasobject:
        obj = obj.item() if obj.ndim == 0 else {i: tuple(v) for i, v in enumerate(obj)}
    if not isinstance(obj, dict):
        raise TargoError(f"{path}: 'pc' is a {type(obj).__name__}, not a mesh pose dict")
    out = {}
    for uid, value in obj.items():
        try:
            mesh, scale, T = value
            if not isinstance(mesh, str) or not _is_4x4(T):  # before np.asarray, which would build any nesting
                raise ValueError
            T = np.asarray(T, float)
            scale = float(scale)
            if not (np.all(np.isfinite(T)) and np.isfinite(scale)):
                raise ValueError
            out[int(uid)] = (mesh, scale, T)
        except (TypeError, ValueError):
            raise TargoError(f"{path}: entry {uid!r} is not (mesh path, scale, finite 4x4 pose)") from None
    return out


def _is_4x4(T) -> bool:
    """A 4x4 array of numbers, or four rows of four numbers (checked without building anything)."""
    if isinstance(T, np.ndarray):
        return T.shape == (4, 4) and T.dtype.kind in "fiu"
    number = (int, float, np.integer, np.floating)
    return (
        isinstance(T, (list, tuple))
        and len(T) == 4
        and all(
            isinstance(r, (list, tuple))
            and len(r) == 4
            and all(isinstance(x, number) and not isinstance(x, bool) for x in r)
            for r in T
        )
    )
