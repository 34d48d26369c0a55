"""The library API: what the CLI calls, usable from scripts and notebooks. Returns plain data; prints nothing."""

from __future__ import annotations

# the façade: every name here is a service's; api.py has no logic of its own (ARCHITECTURE.md)
from .services.batch import (
    SNAPSHOT_VERSION,
    CampaignView,
    campaign_report,
    campaign_snapshot,
    campaign_view,
    import_landing,
    measured_by_hand,
    profile_from_snapshot,
    profile_snapshot,
    run_batch,
)
from .services.calibration.service import (
    calibration_collect,
    calibration_curve,
    calibration_density,
    calibration_mass,
    calibration_train,
    flight_rows,
    import_tracker,
    profiles_using,
)
from .services.cells import describe_profile, hardware_check, new_cell, profile_fit
from .services.planning.service import load_model, make_plan, model_path, planned_angles
from .services.throwing import run_throws

__all__ = [
    "CampaignView", "SNAPSHOT_VERSION", "calibration_collect", "calibration_curve", "calibration_density",
    "calibration_mass", "calibration_train", "campaign_report", "campaign_snapshot", "campaign_view",
    "describe_profile", "flight_rows", "hardware_check", "import_landing", "import_tracker", "load_model",
    "make_plan", "measured_by_hand", "model_path", "new_cell", "planned_angles", "profile_fit",
    "profile_from_snapshot", "profile_snapshot", "profiles_using", "run_batch", "run_throws",
]

#: the façade's re-exports from the services and the support modules, imported when first used (so that the CLI's
#: --help and --version stay fast): the CLI reaches the layers below only through this module
_REEXPORTS = {
    "code_version": "flickctl.support.provenance",
    "default_store_path": "flickctl.support.store",
    "check_output_file": "flickctl.support.paths",
    "check_output_folder": "flickctl.support.paths",
    "make_output_folder": "flickctl.support.paths",
    "parse_quantity": "flickctl.domain.units",
    "resolve_campaign_id": "flickctl.services.manage",
    "list_campaigns": "flickctl.services.manage",
    "list_trials": "flickctl.services.manage",
    "delete_campaign": "flickctl.services.manage",
    "campaign_summary": "flickctl.services.manage",
    "load_campaign": "flickctl.services.campaign",
    "operator_outcome": "flickctl.services.throwing",
    "cell_geometry": "flickctl.services.report",
    "layout": "flickctl.services.report",
    "render": "flickctl.services.report",
    "table2_rows": "flickctl.services.report",
    "total_line": "flickctl.services.report",
    "totals": "flickctl.services.report",
    "campaign_figures": "flickctl.services.plots",
    "scoop_map": "flickctl.services.scoopmap",
    "load_profile": "flickctl.domain.profile",
    "plot_scoop_maps": "flickctl.services.scoopmap",
    "list_objects": "flickctl.services.planning.adapt",
    "reset_object": "flickctl.services.planning.adapt",
}


def __getattr__(name: str):
    module = _REEXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)
