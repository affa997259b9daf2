"""The SSP 1.0 package of the closed loop (cosim/exchange/ssp.py): schema, fmpy's SSP reader, and the
same system run in OMSimulator (cosim/tools/omsimulator.py) against fmpy loops.

The default package is the master's default loop: the L1 FMU's default (variant 6) on bench
sensing, the plant's sensors bound (y at 1 um, the pressures with 200 Pa rms noise), the exchange
u, y, p_P, p_N and F_ext (v and a unconnected: the controller estimates them).

OMSimulator vs fmpy: OMSimulator's fixed-step master accumulates its time, t_(k+1) = t_k + h in
floating point, and passes each FMU h_k = t_(k+1) - t_k, which differs from h = 1e-3 in the last
bits; l1_pneumatic_cosim.master passes t_k = k h and h itself. The plant's error-controlled integrator takes
slightly different internal steps for h_k, so the trajectories part at the 1e-21 m level from
the 9th step on. An fmpy loop that does OMSimulator's time arithmetic reproduces OMSimulator's
trajectory bit for bit over the whole 15 s (test_omsimulator_is_bit_identical_...): same
parameters from the bindings, same evaluation order (F_ext before a is read, measurements before
the controller steps), same values. Against l1_pneumatic_cosim.master the loop stays within 1e-9 (relative)
for the first 2 s; then the L1 law at K = 65, which chatters, amplifies the last-bit difference
to visible size (u apart by volts at single samples), while the statistics of the run (the
docs/model.md section 4 metrics over [5, 15] s) agree: mean |e|, std e and du_rms to 1 %, the extremes max |e|
and max |u| (single samples) to 10 % (measured with the former default, variant 5 on exact
sensing). The default, on bench sensing, takes y at 1 um: the plant's last-bit differences
(measured 3e-14 m/s in v, 7e-9 Pa in the pressures) leave y the master's bit for bit over the
15 s; u reads the pressures too (the velocity regression's pressure rate), so it follows the
master's within rounding (1e-12 V measured, 1e-9 V checked).
"""
from __future__ import annotations

import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import get_connections, read_ssd

from l1_pneumatic_cosim.loop.controllers import l1_unused_parameters
from l1_pneumatic_cosim.tools import omsimulator
from l1_pneumatic_cosim.exchange import ssp
from fmu_util import Instance

H = 1e-3


@pytest.fixture(scope="module")
def ssp_file(fmu_dir, tmp_path_factory):
    return ssp.build_ssp(fmu_dir, tmp_path_factory.mktemp("ssp"))


def _ssd_text(path) -> bytes:
    with zipfile.ZipFile(path) as zf:
        return zf.read("SystemStructure.ssd")


# --- the package --------------------------------------------------------------------------------

def test_package_holds_the_fmus_and_a_valid_ssp_1_0_ssd(ssp_file, fmu_dir):
    with zipfile.ZipFile(ssp_file) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/L1FuzzyController.fmu",
                                         "resources/PneumaticActuator.fmu"]
        for model in ("PneumaticActuator", "L1FuzzyController"):
            assert zf.read(f"resources/{model}.fmu") == (fmu_dir / f"{model}.fmu").read_bytes()
    text = _ssd_text(ssp_file)
    ssp.validate_ssd(text)                       # SSD schema + the inline SSV parameter sets
    from lxml import etree
    root = etree.fromstring(text)
    assert root.tag == "{http://ssp-standard.org/SSP1/SystemStructureDescription}SystemStructureDescription"
    assert root.get("version") == "1.0" and root.get("name") == "L1PneumaticLoop"


def test_invalid_ssd_is_rejected(ssp_file):
    bad = _ssd_text(ssp_file).replace(b'kind="input"', b'kind="sideways"', 1)
    with pytest.raises(ssp.SSPError, match="not valid SSP 1.0"):
        ssp.validate_ssd(bad)


def test_fmpy_reads_the_system(ssp_file):
    ssd = read_ssd(str(ssp_file), validate=True)
    assert ssd.version == "1.0" and ssd.name == "L1PneumaticLoop"
    system = ssd.system
    assert system.name == "loop"
    assert [(c.name, c.kind) for c in system.connectors] == [(n, "input") for n in ssp.EXTERNAL_INPUTS]
    comps = {e.name: e for e in system.elements}
    assert {n: c.source for n, c in comps.items()} == {"plant": "resources/PneumaticActuator.fmu",
                                                       "controller": "resources/L1FuzzyController.fmu"}
    got = {((c.startElement or "") + "." + c.startConnector).lstrip("."): (c.endElement + "." + c.endConnector)
           for c in system.connections}
    # bench sensing, the default: the controller gets y, p_P, p_N (it estimates v and a)
    expected = {"y_ref": "controller.y_ref", "y_ref_d": "controller.y_ref_d", "y_ref_dd": "controller.y_ref_dd",
                "y_ref_ddd": "controller.y_ref_ddd", "F_ext": "plant.F_ext", "plant.y": "controller.y",
                "plant.p_P": "controller.p_P", "plant.p_N": "controller.p_N", "controller.u": "plant.u"}
    assert got == expected and len(system.connections) == 9
    assert set(ssp.CONNECTIONS) == {(k, v) for k, v in expected.items()}
    # fmpy resolves every connected input connector to its source; an unconnected one (v, a)
    # it gives the source of the input before it (fmpy 0.3's get_connections keeps its loop
    # variable): plant.y, which the controller in bench sensing ignores
    pairs = {(f"{a.parent.name}.{a.name}", f"{b.parent.name}.{b.name}") for a, b in get_connections(system)}
    ssd = {(src if "." in src else f"loop.{src}", dst) for src, dst in expected.items()}
    assert ssd <= pairs and {dst for _, dst in pairs - ssd} <= {"controller.v", "controller.a"}


def test_exact_sensing_connects_v_and_a(fmu_dir, tmp_path):
    # the FMU's default law (variant 6) refuses exact sensing: an SSP binding it would fail at
    # initialisation in every tool, so it is not written
    with pytest.raises(ssp.SSPError, match="variant 6 .*needs sensing = 1"):
        ssp.build_ssp(fmu_dir, tmp_path / "refused", sensing="exact")
    assert not (tmp_path / "refused" / "L1PneumaticLoop.ssp").exists()
    path = ssp.build_ssp(fmu_dir, tmp_path, ssp.preset_parameters("exact"), sensing="exact")
    system = read_ssd(str(path), validate=True).system
    got = {((c.startElement or "") + "." + c.startConnector).lstrip("."): (c.endElement + "." + c.endConnector)
           for c in system.connections}
    assert got["plant.v"] == "controller.v" and got["plant.a"] == "controller.a" and len(got) == 11
    bound = ssp.bound_parameters(path)
    assert bound["controller"]["sensing"] == "0"
    assert float(bound["plant"]["y_resolution"]) == 0.0 and float(bound["plant"]["p_noise_std"]) == 0.0
    assert float(bound["controller"]["lambda"]) == 2.5            # the paper's, the exact-state law's
    # a controller bound to exact sensing in a bench package is wired as exact, as on the master
    over = ssp.build_ssp(fmu_dir, tmp_path / "over", parameters={"controller": {"sensing": 0, "variant": 5}})
    assert len(read_ssd(str(over)).system.connections) == 11


def test_connectors_are_the_fmus_inputs_and_outputs_and_every_input_is_fed(ssp_file, fmu_dir):
    """Every input is fed but the controller's v and a, which bench sensing ignores."""
    system = read_ssd(str(ssp_file)).system
    targets = [f"{c.endElement}.{c.endConnector}" for c in system.connections]
    assert len(targets) == len(set(targets))
    for comp in system.elements:
        md = read_model_description(str(fmu_dir / comp.source.split("/")[-1]))
        io = [(v.name, v.causality) for v in md.modelVariables if v.causality in ("input", "output")]
        assert [(c.name, c.kind) for c in comp.connectors] == io
        for name, kind in io:
            if kind == "input" and not (comp.name == "controller" and name in ("v", "a")):
                assert f"{comp.name}.{name}" in targets, f"{comp.name}.{name} is not connected"
    assert not {"controller.v", "controller.a"} & set(targets)


def test_parameter_bindings_carry_the_paper_values_and_the_plant_defaults(ssp_file, fmu_dir):
    bound = ssp.bound_parameters(ssp_file)
    ctrl = {k: float(v) for k, v in bound["controller"].items()}
    md_c = read_model_description(str(fmu_dir / "L1FuzzyController.fmu"))
    c_defaults = {v.name: v.start for v in md_c.modelVariables if v.causality == "parameter"}
    # the paper's values the default variant uses; its bench-tuned gains (lambda 12, not the
    # paper's 2.5 of the exact-state law) are the FMU's, as on the master
    assert {k: ctrl[k] for k in ("alpha", "theta_0", "u_max", "Ts")} == {
        "alpha": 10.0, "theta_0": 0.0, "u_max": 10.0, "Ts": 1e-3}
    assert {k: ctrl[k] for k in ("lambda", "K_pc", "Omega_n", "obs_k", "obs_c", "obs_w0")} == {
        "lambda": 12.0, "K_pc": 4.0, "Omega_n": 40.0, "obs_k": 1262.0, "obs_c": 8.8, "obs_w0": 100.0}
    assert all(ctrl[k] == float(c_defaults[k]) for k in ("lambda", "K_pc", "Omega_n", "obs_k", "obs_c"))
    # the default, variant 6 on bench sensing, ignores K (the paper's 65), theta_max and the
    # paper's Omega bounds: not bound as if they mattered
    assert int(ctrl["variant"]) == 6 and int(ctrl["sensing"]) == 1
    assert not {"K", "Omega_min", "Omega_max", "theta_max"} & set(ctrl)
    params = set(c_defaults)
    assert set(ctrl) == params - l1_unused_parameters(int(ctrl["variant"]), {"sensing": 1})
    # variant 6's estimator is bound at its defaults; Gamma (variants 0-3) and Omega_rate
    # (variant 5) are not bound
    for name in ("k_vel", "k_hf", "dither_A", "Omega_lo", "Omega_hi"):
        assert ctrl[name] == float(c_defaults[name]), name
    assert not {"Gamma", "Omega_rate"} & set(ctrl)
    md_p = read_model_description(str(fmu_dir / "PneumaticActuator.fmu"))
    defaults = {v.name: v.start for v in md_p.modelVariables if v.causality == "parameter"}
    assert set(bound["plant"]) == set(defaults)
    sensors = {"y_resolution": 1e-6, "p_noise_std": 200.0}        # bench sensing: the plant's sensors
    for name, value in bound["plant"].items():
        assert float(value) == float(sensors.get(name, defaults[name])), name
    assert all(float(defaults[name]) == 0.0 for name in sensors)
    assert float(bound["plant"]["M"]) == 17.0 and float(bound["plant"]["C_max"]) == 1e-8


def test_parameters_can_be_overridden_and_unknown_ones_are_refused(fmu_dir, tmp_path):
    path = ssp.build_ssp(fmu_dir, tmp_path, parameters={"controller": {"K_pc": 10.0}, "plant": {"noise_seed": 7}})
    bound = ssp.bound_parameters(path)
    assert float(bound["controller"]["K_pc"]) == 10.0 and bound["plant"]["noise_seed"] == "7"
    with pytest.raises(ssp.SSPError, match="no parameter 'Kappa'"):
        ssp.build_ssp(fmu_dir, tmp_path, parameters={"controller": {"Kappa": 1.0}})
    with pytest.raises(ssp.SSPError, match="variant 6 does not use K$"):
        ssp.build_ssp(fmu_dir, tmp_path, parameters={"controller": {"K": 30.0}})
    with pytest.raises(ssp.SSPError, match="variant 6 does not use Omega_rate$"):
        ssp.build_ssp(fmu_dir, tmp_path, parameters={"controller": {"Omega_rate": 1e3}})
    # the paper-literal law: K and the Omega bounds (the paper's) bound, the filter gain of variants 1-5 not;
    # Omega_n only in bench sensing, where the observer uses it
    paper = ssp.bound_parameters(ssp.build_ssp(fmu_dir, tmp_path / "v0", parameters={"controller": {"variant": 0}}))
    assert float(paper["controller"]["K"]) == 65.0 and "K_pc" not in paper["controller"]
    assert float(paper["controller"]["Omega_max"]) == 20.0 and float(paper["controller"]["Omega_n"]) == 40.0
    exact = ssp.bound_parameters(ssp.build_ssp(fmu_dir, tmp_path / "v0x", parameters={"controller": {"variant": 0}},
                                               sensing="exact"))
    assert float(exact["controller"]["K"]) == 65.0 and not {"K_pc", "Omega_n"} & set(exact["controller"])


def test_cli_writes_the_ssp(fmu_dir, tmp_path):
    from l1_pneumatic_cosim.cli import main
    from l1_pneumatic_cosim.loop.controllers import controller_spec
    assert main(["ssp", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir), "--no-build"]) == 0
    read_ssd(str(tmp_path / "L1PneumaticLoop.ssp"), validate=True)
    # --sensing exact: v and a connected, and the exact-state preset's law bound in place of variant 6
    assert main(["ssp", "--out", str(tmp_path / "exact"), "--fmu-dir", str(fmu_dir), "--no-build",
                 "--sensing", "exact"]) == 0
    path = tmp_path / "exact" / "L1PneumaticLoop.ssp"
    assert len(read_ssd(str(path), validate=True).system.connections) == 11
    bound = ssp.bound_parameters(path)["controller"]
    preset = controller_spec(ssp.EXACT_PRESET).parameters
    assert bound["sensing"] == "0" and {k: float(bound[k]) for k in preset} == {k: float(v) for k, v in preset.items()}


# --- OMSimulator ------------------------------------------------------------------------------------

_not_built = pytest.mark.skipif(
    omsimulator.source() is None,
    reason=f"no OMSimulator: pip package not importable, not built in {omsimulator.cache_dir()} "
           "(run `python -m l1_pneumatic_cosim omsimulator-build`, about 5 min on 2 cores)")


def needs_omsimulator(test):
    """An OMSimulator interoperability test: slow, and skipped without an OMSimulator build."""
    return pytest.mark.slow(_not_built(test))


def fmpy_loop(ssp_file, fmu_dir, stop: float, oms_time: bool, **signal_args) -> np.ndarray:
    """The .ssp's system run with plain fmpy calls in the order of docs/model.md section 4, the
    parameters from the .ssp's bindings. oms_time: communication points as OMSimulator computes
    them (t_(k+1) = t_k + h accumulated, step t_(k+1) - t_k) instead of t_k = k h, step h."""
    bound = ssp.bound_parameters(ssp_file)
    fed = {c.endConnector for c in read_ssd(str(ssp_file)).system.connections
           if c.startElement == "plant" and c.endElement == "controller"}     # bench: no v and a
    n = int(round(stop / H))
    times = np.arange(n + 1) * H
    sig = {k: f(times) for k, f in ssp.external_signals(**signal_args).items()}
    inst = {}
    for role, model in ssp.COMPONENTS.items():
        i = Instance(fmu_dir / f"{model}.fmu", role)
        values = {k: (int(v) if i.types[k] == "Integer" else float(v)) for k, v in bound[role].items()}
        inst[role] = i.initialize(**values)
    plant, ctrl = inst["plant"], inst["controller"]
    out = np.empty((n + 1, 6))
    t = 0.0
    try:
        for k in range(n + 1):
            plant.set(F_ext=sig["F_ext"][k])
            meas = plant.get(*ssp.MEASUREMENTS)
            ctrl.set(**{s: sig[s][k] for s in ssp.EXTERNAL_INPUTS[:4]},
                     **{m: x for m, x in zip(ssp.MEASUREMENTS, meas) if m in fed})
            (u,) = ctrl.get("u")
            plant.set(u=u)
            out[k] = (*meas, u)
            if k == n:
                break
            if oms_time:
                t_next = t + H
                h = t_next - t
            else:
                t, t_next, h = k * H, (k + 1) * H, H
            plant.slave.doStep(t, h)
            ctrl.slave.doStep(t, h)
            t = t_next
    finally:
        for i in inst.values():
            i.free()
    return out


COLUMNS = [f"plant.{m}" for m in ssp.MEASUREMENTS] + ["controller.u"]


@pytest.fixture(scope="module")
def oms_result(ssp_file):
    messages: list[str] = []
    result = omsimulator.simulate_closed_loop(ssp_file, messages=messages)
    return result, messages


@needs_omsimulator
def test_omsimulator_imports_the_ssp_without_warnings(ssp_file):
    # OMSimulator validates the SSD against the SSP schemas (Xerces) and reports deprecated content
    assert omsimulator.import_messages(ssp_file) == []


@needs_omsimulator
def test_omsimulator_is_bit_identical_to_fmpy_with_its_time_arithmetic(oms_result, ssp_file, fmu_dir):
    result, messages = oms_result
    assert messages == []
    assert len(result) == 15001 and result["time"][-1] == pytest.approx(15.0)
    ref = fmpy_loop(ssp_file, fmu_dir, 15.0, oms_time=True)
    for j, name in enumerate(COLUMNS):
        np.testing.assert_array_equal(result[name], ref[:, j], err_msg=name)
    for name, f in ssp.external_signals().items():
        np.testing.assert_array_equal(result[name], f(result["time"]))


def _metrics(y_ref, y, u, t):
    w = (t >= 5.0 - 1e-9) & (t <= 15.0 + 1e-9)
    e = (y_ref - y)[w]
    return {"mean_abs_e": np.mean(np.abs(e)), "std_e": np.std(e), "max_abs_e": np.max(np.abs(e)),
            "max_abs_u": np.max(np.abs(u[w])), "du_rms": np.sqrt(np.mean(np.diff(u[w]) ** 2))}


@needs_omsimulator
def test_omsimulator_agrees_with_the_master(oms_result, ssp_file, fmu_dir):
    from l1_pneumatic_cosim.master import CoSimulation

    result, _ = oms_result
    sim = CoSimulation(fmus={r: fmu_dir / f"{m}.fmu" for r, m in ssp.COMPONENTS.items()},
                       connections=list(ssp.CONNECTIONS), signals=ssp.external_signals(),
                       parameters=ssp.master_parameters(ssp_file), step=H, stop=15.0,
                       record=["plant.v", "plant.a"])      # not connected in bench sensing
    master = sim.run()
    t = result["time"]
    # the first steps are identical; then the step sizes' last bits part them
    for name in COLUMNS:
        np.testing.assert_array_equal(result[name][:9], master[name][:9], err_msg=name)
    early = t <= 2.0
    for name in COLUMNS:
        a, b = result[name][early], master[name][early]
        scale = max(1.0, float(np.max(np.abs(b)))) if name != "plant.y" else 0.05
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, name
    # bench sensing: the measured y (1 um steps) is the master's, bit for bit; u follows it within
    # rounding: the default's velocity regression also reads p_P - p_N, whose last bits the two
    # masters' step sizes part (measured: 1.0e-12 V at most)
    np.testing.assert_array_equal(result["plant.y"], master["plant.y"], err_msg="plant.y")
    assert np.max(np.abs(result["controller.u"] - master["controller.u"])) <= 1e-9
    m_oms = _metrics(result["y_ref"], result["plant.y"], result["controller.u"], t)
    m_master = _metrics(master["y_ref"], master["plant.y"], master["controller.u"], master["time"])
    print({k: (float(m_oms[k]), float(m_master[k])) for k in m_oms})
    # the averages agree to 1 % (measured: 0.2 % for mean |e|, 0.6 % for std e); the extremes,
    # single samples of a chattering signal, to 10 % (measured: 3 % for max |e|)
    for key, rel in (("mean_abs_e", 0.01), ("std_e", 0.01), ("du_rms", 0.01), ("max_abs_e", 0.1), ("max_abs_u", 0.1)):
        assert m_oms[key] == pytest.approx(m_master[key], rel=rel), key


@needs_omsimulator
def test_omsimulator_applies_the_parameter_bindings(fmu_dir, tmp_path):
    # K_pc = 10 and no dither: a loop visibly different from the default one
    params = {"controller": {"K_pc": 10.0, "dither_A": 0.0}}
    path = ssp.build_ssp(fmu_dir, tmp_path, parameters=params)
    result = omsimulator.simulate_closed_loop(path, stop=0.5)
    ref = fmpy_loop(path, fmu_dir, 0.5, oms_time=True)
    np.testing.assert_array_equal(result["controller.u"], ref[:, 5])
    default = omsimulator.simulate_closed_loop(fmu_dir=fmu_dir, stop=0.5)
    assert np.max(np.abs(default["controller.u"] - result["controller.u"])) > 1e-3
    # parameters= sets values on top of the bindings: the default .ssp with K_pc = 10, dither_A = 0
    again = omsimulator.simulate_closed_loop(fmu_dir=fmu_dir, stop=0.5,
                                             parameters={"controller.K_pc": 10.0, "controller.dither_A": 0.0})
    np.testing.assert_array_equal(again["controller.u"], result["controller.u"])


def test_fmpy_ssp_simulation_runs_it(ssp_file):
    """fmpy's own (simple, Jacobi-type) SSP simulator loads and steps the package too; its
    scheme differs from docs/model.md's (outputs reach inputs one step late), so only that it runs."""
    from fmpy.ssp.simulation import simulate_ssp

    signals = {k: (lambda t, f=f: float(f(np.asarray(t)))) for k, f in ssp.external_signals().items()}
    result = simulate_ssp(str(ssp_file), stop_time=0.1, step_size=H, input=signals)
    assert {"plant.y", "controller.u", "y_ref", "F_ext"} <= set(result.dtype.names)
    assert np.all(np.isfinite(result["plant.y"]))
