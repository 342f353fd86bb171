"""consensus_env.cell: one Cell names a controller setting; its names round-trip, its values are
checked by the Scenario's rules, and a cell without the PI servo's KI takes the scenario's."""

import itertools

import pytest

from consensus_env.cell import ALPHAS, DYNAMIC, KINEMATIC, KIS, Cell, scenario_KI, sweep_cells, takes_KI
from consensus_env.control import SERVOS
from consensus_env.scenarios import Scenario, paper_scenario

#: Values beyond the sweep's: an integer, a long decimal, a large and a tiny gain.
MORE = (3, 0.123456789012, 250.0, 1e-7)


def _cells():
    return sweep_cells(ALPHAS + MORE, KIS + MORE) + [Cell(KINEMATIC, a, k) for a, k in itertools.product(MORE, MORE)]


def test_the_sweep_is_the_dynamic_alphas_then_the_kinematic_KIs_at_alpha_0():
    cells = sweep_cells()
    assert [tuple(c) for c in cells] == [(DYNAMIC, a, None) for a in ALPHAS] + [(KINEMATIC, 0.0, k) for k in KIS]
    assert sweep_cells((0.05,), ()) == [Cell("dynamic", 0.05)]
    assert sweep_cells((), (1,)) == [Cell("kinematic", 0.0, 1.0)]


@pytest.mark.parametrize("cell", _cells(), ids=lambda c: c.name)
def test_names_and_stems_round_trip(cell):
    """A stem keeps 12 significant digits, a name 6 (``:g``, as the shipped models were named):
    a name gives back the cell rounded to 6 digits, itself when it has no more."""
    assert Cell.from_name(cell.stem) == cell
    rounded = Cell(cell.controller, float(f"{cell.alpha:.6g}"), None if cell.KI is None else float(f"{cell.KI:.6g}"))
    assert Cell.from_name(cell.name) == rounded and rounded.name == cell.name
    if rounded == cell:
        assert Cell.from_name(cell.name) == cell
    assert Cell.of(cell.stem) == Cell.of(tuple(cell)) == Cell.of(cell.options()) == Cell.of(cell) == cell


@pytest.mark.parametrize("cell", _cells(), ids=lambda c: c.name)
def test_the_names_are_the_old_spellings(cell):
    """The names the studies wrote before there was a Cell, spelled here as they were."""
    c, a, k = cell.controller, cell.alpha, cell.KI
    assert cell.name == f"{c}_alpha{a:g}" + ("" if k is None else f"_KI{k:g}")  # frontier, shipped models
    assert cell.stem == f"{c}_alpha-{a:.12g}" + ("" if k is None else f"_KI-{k:.12g}")  # benchmark, failures
    assert cell.label == f"{c} alpha = {a:g}" + ("" if k is None else f" KI = {k:g}")  # benchmark notes
    assert cell.options() == {"alpha": a, "controller": c, **({} if k is None else {"KI": k})}


def test_a_cell_is_its_settings_values():
    assert Cell("dynamic", 10) == Cell("dynamic", 10.0) and hash(Cell("dynamic", 10)) == hash(Cell("dynamic", 10.0))
    assert isinstance(Cell("dynamic", 10).alpha, float)
    assert tuple(Cell("dynamic", 0.05)) == ("dynamic", 0.05, None)
    controller, alpha, KI = Cell("kinematic", 0, 1)
    assert (controller, alpha, KI) == ("kinematic", 0.0, 1.0)
    with pytest.raises(AttributeError):
        Cell("dynamic", 1.0).alpha = 2.0  # type: ignore[misc]


def test_a_kinematic_cell_without_KI_is_the_scenarios_default():
    default = Scenario().KI
    assert Cell("kinematic", 0.0) == Cell("kinematic", 0.0, default)
    assert Cell("kinematic", 0.0).name == f"kinematic_alpha0_KI{default:g}"
    assert Cell.of({"controller": "kinematic", "alpha": 0.0}).KI == default


def test_KI_belongs_to_the_controllers_that_declare_the_gain():
    declared = {name for name, servo in SERVOS.items() if any(g.name == "KI" for g in servo.gains)}
    assert declared == {KINEMATIC}
    assert {c for c in SERVOS if takes_KI(c)} == declared
    assert scenario_KI(paper_scenario()) is None
    assert scenario_KI(paper_scenario(controller="kinematic", KI=1.0)) == 1.0
    assert Cell("joint_pd", 0.0).KI is None


@pytest.mark.parametrize(
    "args, match",
    [
        (("dinamic", 1.0), "controller must be one of .*'dinamic'"),
        ((None, 1.0), "controller must be one of .*None"),
        (("dynamic", -1.0), "alpha must be >= 0, got -1"),
        (("dynamic", float("nan")), "alpha must be a finite number, got nan"),
        (("dynamic", True), "alpha must be a finite number, got True"),
        (("dynamic", "1"), "alpha must be a finite number, got '1'"),
        (("dynamic", None), "alpha must be a finite number, got None"),
        (("dynamic", 1.0, 10.0), "KI .* applies only .*KI=10.0 with controller='dynamic'"),
        (("joint_pd", 1.0, 0.0), "KI .* applies only .*controller='joint_pd'"),
        (("kinematic", 0.0, -2.0), "KI must be >= 0, got -2"),
        (("kinematic", 0.0, float("inf")), "KI must be finite, got inf"),
        (("kinematic", 0.0, (1.0, 2.0)), r"KI of a cell must be one number, got \(1.0, 2.0\)"),
    ],
)
def test_bad_values_are_refused_naming_the_value(args, match):
    with pytest.raises(ValueError, match=match):
        Cell(*args)
    # the Scenario refuses the same values, with the same words
    fields = dict(zip(("controller", "alpha", "KI"), args))
    if args[0] in SERVOS and not (len(args) == 3 and not takes_KI(args[0])) and not isinstance(args[-1], tuple):
        with pytest.raises(ValueError, match=match.split(",")[0]):
            paper_scenario(**fields)


@pytest.mark.parametrize(
    "name, match",
    [
        ("kinematic_alpha0", "lacks the KI"),
        ("dynamic_alpha0.05_KI3", "KI .* applies only"),
        ("dynamic_alphax", "numbers for alpha and KI, got 'dynamic_alphax'"),
        ("dynamic", "cell name such as"),
        ("cmaes_dynamic_alpha0.05.json", "numbers for alpha and KI"),
        ("cmaes_dynamic_alpha0.05", "controller must be one of .*'cmaes_dynamic'"),
        ("robot_alpha1", "controller must be one of .*'robot'"),
        (3, "cell name such as .*3"),
    ],
)
def test_a_bad_name_is_refused(name, match):
    with pytest.raises(ValueError, match=match):
        Cell.from_name(name)


@pytest.mark.parametrize(
    "value, match",
    [
        (("dynamic", 1.0), "cell must be a Cell, a cell name or"),
        ({"alpha": 1.0, "KD": 3.0}, r"unknown key\(s\) \['KD'\]"),
        (1.0, "cell must be"),
    ],
)
def test_of_refuses_what_is_not_a_cell(value, match):
    with pytest.raises(ValueError, match=match):
        Cell.of(value)


def test_sweep_cells_refuses_a_value_and_a_string():
    with pytest.raises(ValueError, match="alpha must be >= 0, got -1"):
        sweep_cells((-1,), ())
    with pytest.raises(ValueError, match="KIs must be a sequence"):
        sweep_cells((), "10")
