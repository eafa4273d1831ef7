"""`cmake --install --prefix P` puts the package in P/lib/python3.<minor>/dist-packages/nmpc, where
it imports with its own extension and P's libnmpc (RPATH), and finds P's shipped scenarios.
ctest passes NMPC_BUILD_DIR; the test installs into a scratch prefix under it."""
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import pytest

BUILD_DIR = os.environ.get("NMPC_BUILD_DIR")

CHECK = textwrap.dedent("""
    import sys, nmpc, numpy as np
    prefix = sys.argv[1]
    assert nmpc.__file__.startswith(prefix), nmpc.__file__
    assert nmpc._nmpc.__file__.startswith(prefix), nmpc._nmpc.__file__
    libs = {l.split()[-1] for l in open("/proc/self/maps") if "libnmpc.so" in l}
    assert libs and all(l.startswith(prefix) for l in libs), libs
    examples = nmpc._nmpc._shipped_dir("examples")
    assert examples.startswith(prefix), examples
    sc = nmpc.load_scenario(examples + "/vdp.toml")
    res = nmpc.run(sc, method="ms", solver="sqp")
    assert res.x.shape == (40, 2) and res.summary["failures"] == 0
    # A text model compiles against the installed headers (a fresh cache: NMPC_CACHE_DIR).
    text = nmpc.load_scenario(examples + "/vdp_text.toml")
    text.steps = 5
    assert nmpc.run(text, method="ms", solver="sqp").summary["failures"] == 0
    print("installed nmpc OK:", nmpc.__file__)
""")


@pytest.mark.skipif(not BUILD_DIR, reason="needs NMPC_BUILD_DIR (set by ctest)")
def test_install_into_a_prefix_and_import_from_there():
    prefix = pathlib.Path(BUILD_DIR) / "python_install_scratch"
    shutil.rmtree(prefix, ignore_errors=True)
    subprocess.run(["cmake", "--install", BUILD_DIR, "--prefix", str(prefix)], check=True,
                   capture_output=True, text=True)
    minor = f"{sys.version_info.major}.{sys.version_info.minor}"
    site = prefix / "lib" / f"python{minor}" / "dist-packages"
    assert (site / "nmpc" / "__init__.py").is_file()
    assert list((site / "nmpc").glob("_nmpc*.so"))
    # A clean environment: only the installed package on the path, nothing from the build tree.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_LIBRARY_PATH")}
    env["PYTHONPATH"] = str(site)
    env.pop("NMPC_INCLUDE_DIR", None)
    cache = prefix / "model-cache"
    cache.mkdir(mode=0o700)
    env["NMPC_CACHE_DIR"] = str(cache)
    p = subprocess.run([sys.executable, "-c", CHECK, str(prefix.resolve())], env=env, cwd=str(prefix),
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "installed nmpc OK" in p.stdout
    shutil.rmtree(prefix, ignore_errors=True)
