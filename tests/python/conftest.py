"""Shared fixtures of the Python tests: the command line they compare with and the shipped
scenarios. ctest sets NMPC_CLI (the built `nmpc`), NMPC_SOURCE_DIR and PYTHONPATH (the build
tree's package)."""
import csv
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

SOURCE_DIR = pathlib.Path(os.environ.get("NMPC_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))
CLI = os.environ.get("NMPC_CLI", str(SOURCE_DIR / "build" / "nmpc"))
EXAMPLES = SOURCE_DIR / "examples"

# Every method x solver of SPEC.md, as the command line names them.
PAIRS = [("multiple-shooting", "ipopt"), ("multiple-shooting", "sqp"), ("collocation", "ipopt"),
         ("collocation", "sqp"), ("successive-linearization", "qp"), ("successive-linearization", "ipopt")]


def run_cli(*args, check=True):
    """Runs the command line; returns the CompletedProcess (text)."""
    p = subprocess.run([CLI, *map(str, args)], capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"nmpc {' '.join(map(str, args))} exited {p.returncode}: {p.stderr}")
    return p


def read_trajectory(path):
    """trajectory.csv as a dict of columns: floats, except status (str)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    out = {k: np.array(v, dtype=float) for k, v in cols.items() if k != "status"}
    out["status"] = cols["status"]
    return out


def read_summary(path):
    with open(path) as f:
        return json.load(f)


def cli_error(*args):
    """The one-line error the command line prints for bad input (exit status 2), without 'nmpc: '."""
    p = run_cli(*args, check=False)
    assert p.returncode == 2, (p.returncode, p.stderr)
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("nmpc: "), line
    return line[len("nmpc: "):]


@pytest.fixture
def vdp_path():
    return EXAMPLES / "vdp.toml"


@pytest.fixture
def cstr_path():
    return EXAMPLES / "cstr.toml"
