"""The policy studies from Python: the quick studies equal the Rust programs' golden lines,
a study run in pieces (pickled between them, as other processes would) equals the whole,
bad pieces are refused, and the Ray driver's sharded study equals the serial one."""

import json
import os
import pickle
import re
import subprocess
import sys

import pytest

import haptic

from conftest import DATA, REPO, optional

GOLDEN = DATA / "studies"


@pytest.fixture(scope="module")
def table():
    return haptic.TableStudy(quick=True)


@pytest.fixture(scope="module")
def socket():
    return haptic.SocketStudy(quick=True)


def golden(name):
    return (GOLDEN / name).read_text().rstrip("\n")


def pieces(study, count, bounds):
    """The work of ``0..count`` in the pieces between ``bounds``, each pickled and back."""
    cuts = [0, *bounds, count]
    return [pickle.loads(pickle.dumps(study_part))
            for study_part in (study(a, b) for a, b in zip(cuts[:-1], cuts[1:]))]


@pytest.mark.parametrize("name", ["table", "socket"])
def test_the_quick_study_is_the_rust_programs_golden_line(name, table, socket):
    study = table if name == "table" else socket
    line = study.run(format="json")
    assert line == golden(f"{name}_quick.json")
    as_dict = haptic.table_study(quick=True) if name == "table" else haptic.socket_study(quick=True)
    assert as_dict == json.loads(line)


@pytest.mark.parametrize("name", ["table", "socket"])
def test_a_study_in_pickled_pieces_equals_the_whole(name, table, socket):
    study = table if name == "table" else socket
    n, m = study.demonstration_count, study.search_count
    demos = pieces(study.demonstrate, n, [1, 1, n // 2])
    assert [len(d) for d in demos][:2] == [1, 0]
    assert sum(len(d) for d in demos) == n
    learned = pickle.loads(pickle.dumps(study.learn(demos)))
    assert learned.kind == f"{name} learned"
    runs = pieces(lambda a, b: study.search(learned, a, b), m, [m // 3, m // 3 + 1, m - 1])
    assert sum(len(r) for r in runs) == m
    line = study.report(demos, learned, runs, format="json")
    assert line == golden(f"{name}_quick.json")
    assert study.report(demos, learned, runs) == json.loads(line)
    text = study.report(demos, learned, runs, format="text")
    assert "teachers" in text.lower()
    # A part is bytes and back, unchanged.
    again = haptic.StudyPart.from_bytes(runs[0].to_bytes())
    assert again.to_bytes() == runs[0].to_bytes() and len(again) == len(runs[0])


def test_bad_pieces_are_refused_with_a_message(table, socket):
    n, m = table.demonstration_count, table.search_count
    demos = table.demonstrate()
    learned = table.learn(demos)
    with pytest.raises(ValueError, match="30 demonstrations"):
        table.demonstrate(0, n + 1)
    with pytest.raises(ValueError):
        table.search(learned, m, m + 1)
    with pytest.raises(ValueError, match="demonstrations"):
        table.learn(table.demonstrate(0, n - 1))
    # Out of order.
    with pytest.raises(ValueError):
        table.learn([table.demonstrate(2, n), table.demonstrate(0, 2)])
    runs = table.search(learned, 0, m)
    with pytest.raises(ValueError):
        table.report(demos, learned, table.search(learned, 0, m - 1))
    # Parts of the wrong kind, of the other study, or of other settings.
    with pytest.raises(ValueError, match="learned"):
        table.search(demos, 0, 1)
    with pytest.raises(ValueError, match="another study"):
        socket.learn(demos)
    other = haptic.TableStudy(quick=True, seed=4)
    with pytest.raises(ValueError, match="another study"):
        other.report(demos, learned, runs)
    with pytest.raises(ValueError):
        table.learn([1, 2])
    with pytest.raises(ValueError, match="not a study part"):
        haptic.StudyPart.from_bytes(b"{}")
    with pytest.raises(ValueError, match="format"):
        table.report(demos, learned, runs, format="yaml")
    # Bad settings are refused at construction.
    with pytest.raises(ValueError):
        haptic.TableStudy(runs=1)
    with pytest.raises(ValueError):
        haptic.SocketStudy(demos=1)


def test_the_readme_example_of_the_studies_runs():
    text = (REPO / "python" / "README.md").read_text()
    section = text[text.index("## The studies"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    exec(compile(code, "python/README.md", "exec"), {})


def test_settings_are_the_programs(table, socket):
    assert table.config == {"seed": 3, "uniform_runs": 6, "runs": 3, "demos": 2,
                            "particles": 500, "max_steps": 200, "beta": 250.0}
    assert haptic.TableStudy().config["particles"] == 2000
    assert socket.config["seed"] == 7 and socket.config["grid"] == [1, 3, 2]
    assert haptic.SocketStudy().config["grid"] == [3, 10, 5]
    assert table.demonstration_count == 15 * 2
    assert table.search_count == 4 * (6 + 4 * 3)


def test_the_study_sharded_over_ray_equals_the_serial_run():
    optional("ray")  # CI installs it, and sets HAPTIC_REQUIRE_OPTIONAL: no skip there
    script = REPO / "python" / "examples" / "study_on_ray.py"
    out = subprocess.run(
        [sys.executable, str(script), "--study", "table", "--shards", "4", "--quick", "--check",
         "--num-cpus", "2"],
        capture_output=True, text=True, timeout=900, env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "byte-identical" in out.stderr
    assert out.stdout.strip().splitlines()[-1] == golden("table_quick.json")
