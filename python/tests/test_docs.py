"""The README's example runs, every class and method has a docstring, and the type stub names
exactly the public API."""

import ast
import pathlib
import re

import haptic

HERE = pathlib.Path(__file__).resolve().parents[1]
CLASSES = [
    haptic.ContactSensor,
    haptic.HistogramFilter,
    haptic.JointHistogram,
    haptic.MeasurementMemoryFilter,
    haptic.PointMassFilter,
    haptic.ParticleFilter,
    haptic.Generator,
    haptic.Gmm,
    haptic.SpeedLaw,
    haptic.Greedy,
    haptic.GmmPolicy,
    haptic.Hybrid,
    haptic.Lwr,
    haptic.Transitions,
    haptic.FittedPolicyEvaluation,
    haptic.ActorCritic,
    haptic.RangeLikelihood,
    haptic.Lookahead,
    haptic.Plan,
    haptic.StudyPart,
    haptic.TableStudy,
    haptic.SocketStudy,
]
FUNCTIONS = [
    haptic.replay,
    haptic.td_errors,
    haptic.rescale_unit,
    haptic.q_em,
    haptic.expected_entropies,
    haptic.ln_normal_cdf,
    haptic.table_study,
    haptic.socket_study,
]


def test_the_readme_example_runs():
    text = (HERE / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 12
    exec(compile(code, "README.md", "exec"), {})


def public(cls):
    return [n for n in dir(cls) if not n.startswith("_")]


def test_every_class_and_method_is_documented():
    for cls in CLASSES:
        assert cls.__doc__ and len(cls.__doc__) > 80, cls
        assert cls.__module__ == "haptic"
        for name in public(cls):
            doc = getattr(cls, name).__doc__
            assert doc and len(doc.strip()) > 10, f"{cls.__name__}.{name}"
    assert haptic.replay.__doc__ and "ndarray" in haptic.replay.__doc__
    for f in FUNCTIONS:
        assert f.__doc__ and len(f.__doc__) > 80, f.__name__


def test_the_stub_matches_the_module():
    tree = ast.parse((HERE / "haptic" / "__init__.pyi").read_text())
    stubbed = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            names = {n.name for n in node.body if isinstance(n, ast.FunctionDef)}
            for base in node.bases:
                if isinstance(base, ast.Name) and base.id in stubbed:
                    names |= stubbed[base.id]
            stubbed[node.name] = names
    for cls in CLASSES:
        stub = {n for n in stubbed[cls.__name__] if not n.startswith("_")}
        assert set(public(cls)) == stub, cls.__name__
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert functions == {f.__name__ for f in FUNCTIONS}
    exported = next(
        n.value for n in tree.body
        if isinstance(n, ast.Assign) and n.targets[0].id == "__all__"
    )
    assert sorted(ast.literal_eval(exported)) == sorted(haptic.__all__)
