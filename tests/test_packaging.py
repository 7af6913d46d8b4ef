"""Finding 10: a non-editable install carries its migrations. The wheel is built from this
tree, installed into a fresh virtual environment (dependencies borrowed from the test
environment by a path entry, not by the editable install), and migrates a new database."""

from __future__ import annotations

import site
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # builds and installs a wheel

ROOT = Path(__file__).resolve().parent.parent


def test_an_installed_wheel_migrates_a_database(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels), str(ROOT)], check=True, cwd=tmp_path)
    wheel = next(wheels.glob("beacon_lab-*.whl"))
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    target = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 check=True, capture_output=True, text=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                    str(wheel)], check=True)
    # the test environment's packages (sqlalchemy, alembic, ...) as a plain path entry: the
    # editable install's own .pth files there are not processed, so `service` comes from the wheel
    deps = [p for p in {sysconfig.get_paths()["purelib"], *site.getsitepackages()} if Path(p).is_dir()]
    (target / "zz_test_deps.pth").write_text("\n".join(deps) + "\n")
    db = tmp_path / "fresh.db"
    out = subprocess.run([str(python), "-c", "import service, sys; print(service.__file__); "
                          "from service.cli import main; sys.argv = ['beacon-service', 'migrate']; main()"],
                         cwd=tmp_path, capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin", "BEACON_DATABASE_URL": f"sqlite:///{db}"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.splitlines()[0].startswith(str(target)), out.stdout
    assert (target / "service" / "migrations" / "alembic.ini").is_file()  # the top-level folder, shipped
    # every template and static file of the pages, vendored assets and the favicon included
    pages = ROOT / "service" / "pages"
    shipped = {p.relative_to(pages) for d in ("templates", "static") for p in (pages / d).rglob("*") if p.is_file()}
    missing = sorted(str(p) for p in shipped if not (target / "service" / "pages" / p).is_file())
    assert not missing, f"the wheel lacks {missing}"
    assert "database at head" in out.stdout
    import sqlite3

    with sqlite3.connect(db) as conn:
        head = max(p.name.split("_")[0] for p in (ROOT / "migrations/versions").glob("0*.py"))
        assert conn.execute("SELECT version_num FROM alembic_version").fetchone()[0] == head
        assert conn.execute("SELECT count(*) FROM maps WHERE builtin").fetchone()[0] == 3
