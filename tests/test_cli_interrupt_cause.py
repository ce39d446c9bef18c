"""Ctrl-C that lands inside a C function: CPython reports it as that function's
SystemError ("returned a result with an exception set") with the KeyboardInterrupt as its
cause. `handrecon` must still end as interrupted (130, one line), not as an internal
error."""

from __future__ import annotations

import importlib

# The module, not the Typer object the package exports under the same name.
app_mod = importlib.import_module("handrecon.cli.app")


def _raising(exc: BaseException):
    def app(**_kw):
        raise exc
    return app


def test_an_interrupt_inside_a_c_call_ends_as_interrupted(monkeypatch, capsys) -> None:
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("<built-in function fspath> returned a result with an exception set") from ki
    except SystemError as wrapped:
        monkeypatch.setattr(app_mod, "app", _raising(wrapped))
    assert app_mod.main(["calibrate"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["handrecon: interrupted"]


def test_a_system_error_of_its_own_is_still_an_internal_error(monkeypatch, capsys) -> None:
    monkeypatch.setattr(app_mod, "app", _raising(SystemError("a real bug")))
    monkeypatch.delenv("HANDRECON_DEBUG", raising=False)
    assert app_mod.main(["calibrate"]) == 3
    assert "internal error: SystemError: a real bug" in capsys.readouterr().err
