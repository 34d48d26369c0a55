"""Emulated devices, kept apart from the drivers in :mod:`flickctl.hardware`: the emulated cell and the bench cell
(:mod:`.emulator`), the fake UR controller that the real ur_rtde library talks to (:mod:`.fake_ur`), its ur_rtde-side
client for the emulated cell (:mod:`.ur_link`) and the emulated IR sensor (:mod:`.ir_sensor`). Nothing in the drivers
imports from here; the emulated cell wires the drivers to these devices."""
