"""`herd relay` refuses, before it opens anything, a set-up where it would have no link of its own."""
from __future__ import annotations

from typer.testing import CliRunner

from herd.cli import app

runner = CliRunner()


def test_a_profile_without_a_relay_link_is_refused_with_what_to_give(monkeypatch):
    monkeypatch.delenv("HERD_CONFIG", raising=False)
    result = runner.invoke(app, ["relay", "--profile", "lab"])
    assert result.exit_code == 2
    assert "relay_url" in result.output and "--vehicle" in result.output


def test_the_services_own_link_is_refused(monkeypatch):
    monkeypatch.delenv("HERD_CONFIG", raising=False)
    result = runner.invoke(app, ["relay", "--profile", "sitl", "--vehicle", "udpin://0.0.0.0:14540"])
    assert result.exit_code == 2
    assert "the service's own link" in result.output
