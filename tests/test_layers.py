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
    from flickctl.services.calibration.flights import CalibrationFlights
    from flickctl.services.calibration.model import LearnedFingerModel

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


def test_torch_is_imported_only_by_the_training_module():
    importers = []
    for path in sorted((ROOT / "flickctl").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n == "torch" or n.startswith("torch.") for n in names):
                importers.append(path.relative_to(ROOT / "flickctl").as_posix())
    assert sorted(set(importers)) == ["services/calibration/training.py"]


def test_the_planner_warns_of_a_command_the_scoop_precheck_calls_infeasible():
    from flickctl.services.calibration.model import LearnedFingerModel
    from flickctl.services.planning.planner import plan_throw

    model = LearnedFingerModel.load(ROOT / "calibration" / "lab" / "model.json")
    lab = plan_throw(LP.profile, "disc24", bucket="bucket1", model=model)
    assert not any("scoop pre-check" in n for n in lab.notes)  # the lab blade (mu 0.3) scoops up to 73 deg
    # a blade of friction 3 pushes an object struck steeper than atan(1/3) = 18.4 deg away (Eq. (1))
    sticky = LP.profile.model_copy(update={"contact": LP.profile.contact.model_copy(update={"finger_friction": 3.0})})
    plan = plan_throw(sticky, "disc24", bucket="bucket1", model=model)
    assert plan.alpha_i is not None and plan.alpha_i > math.atan(1 / 3.0)
    warning = [n for n in plan.notes if "scoop pre-check calls this command infeasible" in n]
    assert len(warning) == 1 and "pushes the object away" in warning[0]


@pytest.mark.parametrize("h, r, c", [(0.6, 0.6, 0.05), (0.5, 0.5, 0.0), (0.7, 0.45, 0.08)])
@pytest.mark.parametrize("v", [0.2, 0.5, 1.0, 1.5])
@pytest.mark.parametrize("k", [0.02, 0.05, 0.1])
def test_the_planners_drag_model_against_the_rk4_reference(h, r, c, v, k):
    """planned_flight adds to the calibrated (stationary) flight the arm's v·t and the first-order difference in
    drag between the faster launch and the stationary one. The reference: ballistics.sample_trajectory's RK4 with
    quadratic drag k, landing of the faster launch minus that of the stationary one. The first-order model is off
    by second-order terms; over apexes 0.45-0.7 m, arm speeds 0.2-1.5 m/s and k 0.02-0.1 1/m (the catalog's tumbling
    discs and PCBs: about 0.04-0.06) it was measured within 1.6 % of the shift v·T (9 mm at most, on 1.07 m); the
    bound is 2 %."""
    from flickctl.domain import ballistics as B

    vx0, vz0 = B.launch_velocity(h, r, 0.0, c=c)
    planned = B.planned_flight(h, r, c, v, k)[-1, 1] - B.planned_flight(h, r, c, 0.0, k)[-1, 1]
    drag = B.Drag(mass=1.0, cd=1.0, area=2 * k / B.AIR_DENSITY)  # k = ½·ρ·Cd·A/m
    assert drag.k == pytest.approx(k, rel=1e-12)
    rk4 = (B.sample_trajectory(0.0, c, vx0 + v, vz0, drag=drag, dt=1e-4)[-1, 1]
           - B.sample_trajectory(0.0, c, vx0, vz0, drag=drag, dt=1e-4)[-1, 1])
    assert abs(planned - rk4) <= 0.02 * v * B.flight_time(h, c=c)


def test_the_operator_is_asked_until_the_answer_is_a_landing_the_cell_has():
    from flickctl.services.throwing import operator_outcome

    answers = iter(["maybe", " bucket2 ", "bar"])
    asked = []

    def ask(q):
        asked.append(q)
        return next(answers)

    enter = operator_outcome(ask)
    o = enter(LP.profile, "bucket1")
    assert len(asked) == 2 and asked[0] == "where did it land? (bucket1 / bucket2 / short / long / bar / none)"
    b2 = LP.profile.cell.bucket("bucket2")
    assert (o.outcome, o.bucket, o.target_bucket, o.landing_x_m, o.bar_cleared) == (
        "in_bucket", "bucket2", "bucket1", b2.range, True)
    o = enter(LP.profile, "bucket1")
    assert (o.outcome, o.bar_cleared, o.bucket) == ("hit_bar", False, None)
