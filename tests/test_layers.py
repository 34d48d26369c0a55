"""Issue 13: the port as a template (one clip for every adapter), its context manager's cleanup, the backend
registry, and the finger model's one Protocol (no probes of the backend or the model above the port)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest

from flickctl.domain.finger_model import FingerModel, FlightTable
from flickctl.domain.kinematics import FiveBarKinematics
from flickctl.domain.port import Backend, CellState, Command, ThrowSetup
from flickctl.domain.profile import load_profile
from flickctl.errors import BackendError, FlickctlError

ROOT = Path(__file__).resolve().parent.parent
LP = load_profile(ROOT / "profiles" / "lab.yaml")


class _Recorder(Backend):
    """The least adapter: it records what the template hands to ``_send_internal``."""

    name = "recorder"

    def __init__(self, fail_connect: bool = False):
        self.profile = LP.profile
        self.kin = FiveBarKinematics.from_finger(self.profile.finger)
        self.fail_connect = fail_connect
        self.opened = False
        self.disconnects = 0
        self.internal: list[Command] = []

    @property
    def connected(self) -> bool:
        return self.opened and not self.fail_connect

    def connect(self) -> None:
        self.opened = True  # half-way: something is open when the rest fails
        if self.fail_connect:
            raise BackendError("the second device did not answer")

    def disconnect(self) -> None:
        self.disconnects += 1
        self.opened = False

    def reset(self, setup: ThrowSetup) -> CellState:
        self.clips = []
        return CellState(0.0, 0.0, 0.0, setup.start_motor_pos, (0.0, 0.0), (0.0, 0.0), None)

    def _send_internal(self, command: Command) -> Command:
        self.internal.append(command)
        return command

    def step(self) -> CellState:
        raise NotImplementedError


def test_send_clips_the_setpoint_and_the_arm_speed_logs_each_clip_and_returns_what_was_sent():
    be = _Recorder()
    f = LP.profile.finger
    too_far = f.alpha_limits[1] + math.radians(10)
    sp = tuple(float(v) for v in be.kin.motors_from_config(too_far, f.delta_i))
    v_max = LP.profile.arm.max_speed
    sent = be.send(Command(v_max + 1.0, sp, 5.0, 0.1))  # type: ignore[arg-type]
    assert be.internal == [sent]  # the adapter got the clipped command once, and it is what send returns
    alpha, _ = be.kin.config_from_motors(*sent.setpoint)
    assert alpha == pytest.approx(f.alpha_limits[1], abs=1e-9)
    assert sent.arm_velocity == v_max
    assert sent.kp == 5.0 and sent.kd == 0.1  # the plant's gains go as given (no gain limits)
    assert [c.what for c in be.clips] == ["alpha", "arm_velocity"]
    assert be.clips[1].requested == v_max + 1.0 and be.clips[1].sent == v_max


def test_a_command_inside_the_limits_goes_unchanged_and_logs_nothing():
    be = _Recorder()
    f = LP.profile.finger
    sp = tuple(float(v) for v in be.kin.motors_from_config(f.alpha_i_range[0], f.delta_i))
    sent = be.send(Command(0.2, sp, 5.0, 0.1))  # type: ignore[arg-type]
    assert sent.arm_velocity == 0.2 and sent.setpoint == pytest.approx(sp, abs=1e-12)
    assert be.clips == []


def test_enter_cleans_up_a_connect_that_failed_and_raises_its_error():
    be = _Recorder(fail_connect=True)
    with pytest.raises(BackendError, match="the second device did not answer"):
        with be:
            pytest.fail("the body must not run after a failed connect")
    assert be.disconnects == 1 and not be.opened


def test_the_port_declares_flight_and_timing():
    be = _Recorder()
    assert be.flight is None and be.timing is None and be.simulation() is None


def test_the_registry_names_every_backend_and_refuses_an_unknown_one():
    from flickctl.services.throwing import BACKENDS, make_backend

    assert set(BACKENDS) == {"sim", "hardware"}
    with pytest.raises(BackendError, match=r"unknown backend 'plant'; available: sim, hardware"):
        make_backend("plant", LP)


def _protocol_members(proto) -> set[str]:
    names = set(getattr(proto, "__annotations__", {}))
    names |= {n for n, v in vars(proto).items() if not n.startswith("_") and (callable(v) or isinstance(v, property))}
    return names


def test_the_finger_models_implement_every_member_of_the_protocol():
    from flickctl.services.calibration.curve import _InMemoryModel
    from flickctl.services.calibration.model import CalibrationFlights, LearnedFingerModel

    members = _protocol_members(FingerModel)
    assert {"hash", "query_c", "flights", "predict", "predict_batch", "forward", "forward_c", "forward_drag",
            "outside_box", "n_train", "domain"} <= members
    model = LearnedFingerModel.load(ROOT / "calibration" / "lab" / "model.json")
    for name in members:
        assert hasattr(model, name), name
    for name in members - {"hash", "query_c"}:  # set per instance by the in-memory model's constructor
        assert hasattr(_InMemoryModel, name), name
    assert model.flights is not None
    for name in _protocol_members(FlightTable) - {"rows"}:
        assert hasattr(CalibrationFlights, name), name


@pytest.mark.parametrize("module", ["services/planning/planner.py", "services/throwing.py", "api.py"])
def test_no_probe_of_the_backend_or_the_finger_model(module):
    """getattr/hasattr on a backend or a model above the port would mean the contract lacks something."""
    tree = ast.parse((ROOT / "flickctl" / module).read_text())
    probes = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "hasattr")
                and node.args and isinstance(node.args[0], ast.Name)
                and node.args[0].id in ("backend", "be", "plant", "model", "flights")):
            probes.append(f"{node.func.id}({node.args[0].id}, ...) at line {node.lineno}")
    assert probes == []


def test_collect_flicks_the_objects_the_catalog_marks_trained():
    from flickctl.services.calibration.collect import sample_plan, training_objects

    assert training_objects(LP.profile) == ("disc14", "disc24", "disc33", "disc43")  # the paper's four (Sec. III-A)
    objects = {name: o.model_copy(update={"trained": name in ("disc24", "pcb1")})
               for name, o in LP.profile.objects.items()}
    other = LP.profile.model_copy(update={"objects": objects})
    assert [j["object"] for j in sample_plan(other, 4, seed=0)] == ["disc24", "pcb1", "disc24", "pcb1"]


def test_collect_refuses_a_catalog_with_no_trained_object():
    from flickctl.services.calibration.collect import training_objects

    objects = {name: o.model_copy(update={"trained": False}) for name, o in LP.profile.objects.items()}
    none = LP.profile.model_copy(update={"objects": objects})
    with pytest.raises(FlickctlError, match="no object is marked 'trained: true'") as e:
        training_objects(none, "profiles/x.yaml")
    assert e.value.field == "objects.*.trained" and e.value.file == "profiles/x.yaml"
