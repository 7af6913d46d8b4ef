"""docker-compose.yml parses and names the services and environment the code reads."""

from pathlib import Path

import yaml

from service.settings import Settings, token_digest

ROOT = Path(__file__).resolve().parent.parent


def test_compose_names_services_and_environment(monkeypatch):
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"postgres", "service", "worker"} <= set(services)
    fields = {f"BEACON_{name.upper()}" for name in Settings.model_fields}
    service_env = services["service"]["environment"]
    assert set(service_env) <= fields, set(service_env) - fields
    assert service_env["BEACON_DATABASE_URL"].startswith("postgresql+psycopg://")
    for key, value in service_env.items():
        monkeypatch.setenv(key, str(value))
    settings = Settings()  # parsed exactly as the service parses its environment
    assert settings.database_url == service_env["BEACON_DATABASE_URL"]
    assert any("worker" in scopes for scopes in settings.tokens.values())
    worker_env = services["worker"]["environment"]
    # the worker CLI reads exactly these variables (typer envvar options)
    from typer.main import get_command

    from worker.cli import cli

    serve = get_command(cli).commands["serve"]
    envvars = {p.envvar for p in serve.params if p.envvar}
    assert set(worker_env) <= envvars
    # only the token's digest is held once the settings are read
    assert "sha256:" + token_digest(worker_env["BEACON_TOKEN"]) in settings.tokens
    assert worker_env["BEACON_TOKEN"] not in repr(settings)
    assert "artifacts" in compose["volumes"]
    assert (ROOT / "Dockerfile").read_text().count("torch==2.13.0") == 1


def test_ci_script_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    readme = (ROOT / "README.md").read_text()
    assert "make test" in ci and "make test" in readme and "make demo" in readme
