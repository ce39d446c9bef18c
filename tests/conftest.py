"""Shared fixtures. Fixture names are namespaced by their owner's module to avoid clashes."""

from __future__ import annotations

import pytest


@pytest.fixture
def fake_capture_factory(monkeypatch):
    """A FakeCaptureFactory (tests/fakes.py) installed as the device factory of
    handrecon.sources; the /dev/video<index> paths it declares pass the device check."""
    from fakes import FakeCaptureFactory

    from handrecon import sources

    factory = FakeCaptureFactory()
    monkeypatch.setattr(sources, "check_device", factory.check_device)
    monkeypatch.setattr(sources, "default_capture_factory", factory)
    return factory
