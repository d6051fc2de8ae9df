"""The ``autopilot_failsafes`` section of a mission config (``gcs.config.loader`` calls it)."""

from __future__ import annotations

from gcs.common.errors import ConfigError
from gcs.config import checks as cc
from gcs.config.schema import (
    FAILSAFE_ACTIONS,
    AutopilotFailsafesConfig,
    FailsafeBatteryConfig,
    FailsafeFenceConfig,
    FailsafeGcsLossConfig,
)


def parse_failsafes(raw: object, has_origin: bool, max_altitude_m: float) -> AutopilotFailsafesConfig:
    """``autopilot_failsafes``; the fence is on by default only when there is an ``origin`` (it is
    uploaded in latitude/longitude), and asking for it without one is an error."""
    path = "autopilot_failsafes"
    sec = cc.Section(raw, path, cc.field_names(AutopilotFailsafesConfig))
    gsec = cc.Section(sec.raw("gcs_loss", {}), f"{path}.gcs_loss", cc.field_names(FailsafeGcsLossConfig))
    bsec = cc.Section(sec.raw("battery", {}), f"{path}.battery", cc.field_names(FailsafeBatteryConfig))
    fsec = cc.Section(sec.raw("fence", {}), f"{path}.fence", cc.field_names(FailsafeFenceConfig))
    g, b, f = FailsafeGcsLossConfig(), FailsafeBatteryConfig(), FailsafeFenceConfig()
    fence_on = fsec.flag("enabled", has_origin)
    if fence_on and not has_origin:
        raise ConfigError(fsec.field("enabled"), "the fence is uploaded in latitude/longitude: it needs `origin`")
    max_alt = fsec.number("max_alt_m", None, gt=0.0, optional=True)
    if max_alt is not None and max_alt <= max_altitude_m:
        raise ConfigError(fsec.field("max_alt_m"), f"{max_alt:g} m is not above the highest vehicles[].altitude_m "
                                                   f"({max_altitude_m:g} m): the fence would stop the mission")
    return AutopilotFailsafesConfig(
        enabled=sec.flag("enabled", AutopilotFailsafesConfig.enabled),
        gcs_loss=FailsafeGcsLossConfig(
            action=str(gsec.string("action", g.action, choices=FAILSAFE_ACTIONS)),
            timeout_s=cc.present(gsec.number("timeout_s", g.timeout_s, gt=0.0, le=120.0))),
        battery=FailsafeBatteryConfig(
            action=str(bsec.string("action", b.action, choices=FAILSAFE_ACTIONS)),
            low_voltage_v=bsec.number("low_voltage_v", None, gt=0.0, optional=True)),
        fence=FailsafeFenceConfig(
            enabled=fence_on,
            margin_m=cc.present(fsec.number("margin_m", f.margin_m, ge=0.0)),
            action=str(fsec.string("action", f.action, choices=FAILSAFE_ACTIONS)),
            max_alt_m=max_alt))
