"""A wheel (not an editable install) works: it carries the scene suites and runs a session.

Slow (it builds the wheel and records 10 s): ``make test-all`` runs it.  The wheel goes into
a fresh virtual environment whose only other entry is the dependencies of this one, so it
is the wheel's own files, not the checkout, that the commands import.
"""

from __future__ import annotations

import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_wheel_install_lists_suites_records_a_session_and_reads_it(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels), str(ROOT)], check=True, timeout=600)
    wheel = next(wheels.glob("vslam_explore-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    # the dependencies of this environment, as a plain path: its .pth files (our editable
    # install among them) are not processed, so `import replay` can only find the wheel
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    Path(purelib, "deps.pth").write_text("\n".join(sorted(set(deps))) + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "-q", str(wheel)], check=True, timeout=300)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VSLAM_SUITES")}
    run = dict(cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    where = subprocess.run([str(py), "-c", "import recorder, replay; print(recorder.__file__, replay.__file__)"],
                           **run)
    assert where.returncode == 0 and str(ROOT) not in where.stdout, where.stdout + where.stderr
    listing = subprocess.run([str(venv / "bin" / "vslam-record"), "scenes", "list", "bench31"], **run)
    assert listing.returncode == 0, listing.stderr
    assert "bench31/31" in listing.stdout
    log = tmp_path / "s.mcap"
    rec = subprocess.run([str(venv / "bin" / "vslam-record"), "session", "--scene", "bench31/03", "--duration",
                          "10", "-q", "-o", str(log)], **run)
    assert rec.returncode == 0, rec.stderr
    info = subprocess.run([str(venv / "bin" / "vslam-replay"), "info", str(log)], **run)
    assert info.returncode == 0 and "[complete]" in info.stdout, info.stdout + info.stderr
