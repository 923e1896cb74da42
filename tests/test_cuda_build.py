"""Every Warp module of the package builds for CUDA (sm_80 and sm_90), on a
machine without a GPU: NVRTC compiles the generated CUDA source to PTX, so a
CPU-only construct in a native snippet (a ``__builtin_*``, a libc call) fails
here instead of on the first GPU a user has.

The PTX goes to a folder of the kernel cache; Warp skips a module whose
hashed output is already there, so only the first run after a kernel change
pays the compile (see ``test_build_is_cached``).
"""

import importlib
import os
import pkgutil

import pytest
import warp as wp

import warpmorph
from warpmorph import kernels as kernel_package
from warpmorph.runtime import kernel_cache_dir

ARCHS = (80, 90)


def _kernel_modules():
    """Every module of warpmorph that defines a Warp kernel (kernels/*.py and any other)."""
    names = [f"warpmorph.kernels.{m.name}" for m in pkgutil.iter_modules(kernel_package.__path__)]
    for m in pkgutil.walk_packages(warpmorph.__path__, "warpmorph."):
        if not m.name.startswith(("warpmorph.kernels", "warpmorph.__main__")) and not m.ispkg:
            names.append(m.name)
    found = []
    for name in sorted(set(names)):
        try:
            module = importlib.import_module(name)
        except ImportError:  # optional dependencies (usd, nvmath) absent
            continue
        warp_module = wp.get_module(module.__name__)
        if any(not k.is_generic or k.overloads for k in warp_module.kernels.values()):
            found.append(module)
    return found


MODULES = _kernel_modules()


def test_kernel_modules_found():
    names = {m.__name__ for m in MODULES}
    assert {"warpmorph.kernels.frame", "warpmorph.kernels.face_setup", "warpmorph.kernels.triangular_solve"} <= names


@pytest.mark.parametrize("arch", ARCHS)
@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_module_builds_for_cuda(module, arch):
    out = os.path.join(kernel_cache_dir(), "cuda-build-check")
    paths = wp.compile_aot_module(module, arch=arch, module_dir=out, use_ptx=True)
    assert paths and all(os.path.getsize(p) > 0 for p in paths)


def test_cpu_only_builtin_is_caught(tmp_path):
    """The check itself can fail: a native snippet with a CPU-only builtin does not build for CUDA."""
    source = tmp_path / "cpu_only_kernels.py"
    source.write_text(
        "import warp as wp\n\n"
        "@wp.func_native('return __builtin_rint(x);')\n"
        "def native_rint(x: wp.float64) -> wp.float64: ...\n\n"
        "@wp.kernel(enable_backward=False)\n"
        "def k(a: wp.array(dtype=wp.float64)):\n"
        "    i = wp.tid()\n"
        "    a[i] = native_rint(a[i])\n"
    )
    spec = importlib.util.spec_from_file_location("warpmorph_cpu_only_probe", source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(Exception, match="CUDA kernel build failed"):
        wp.compile_aot_module(module, arch=90, module_dir=str(tmp_path / "out"), use_ptx=True)
