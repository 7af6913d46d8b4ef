"""What pyproject.toml cannot say beside a package search: the top-level ``migrations/``
folder ships inside the wheel as ``service/migrations`` (``service.migrate`` looks there
first, then beside the package in a checkout). Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["beaconlib*", "service*", "worker*"]),
              "service.migrations", "service.migrations.versions"],
    package_dir={"service.migrations": "migrations", "service.migrations.versions": "migrations/versions"},
    package_data={
        "beaconlib": ["data/*.txt", "data/*.json"],
        "service.pages": ["templates/*.html", "static/*.js", "static/*.css", "static/*.svg", "static/vendor/*/*"],
        "service.migrations": ["alembic.ini", "script.py.mako"],
    },
)
