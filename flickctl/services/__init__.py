"""The services: what a command does, composed from the domain and the adapters (planning, throwing, campaigns,
calibration, reports). The library API (:mod:`flickctl.api`) is a façade over these."""
