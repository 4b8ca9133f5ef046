"""The README's Python example runs as written, and so does examples/python/constant_velocity.py."""
import os
import re
import subprocess
import sys

from conftest import SOURCE_DIR


def python_env():
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    return env


def test_readme_example_runs_as_written(tmp_path):
    readme = (SOURCE_DIR / "README.md").read_text()
    found = re.search(r"<!-- python-example -->\n```python\n(.*?)```", readme, re.S)
    assert found, "README.md has no <!-- python-example --> block"
    code = found.group(1)
    assert len(code.strip().splitlines()) <= 12
    script = tmp_path / "readme_example.py"
    script.write_text(code)
    p = subprocess.run([sys.executable, str(script)], cwd=SOURCE_DIR, env=python_env(), capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 3
    assert lines[0].split()[0] in {"True", "False"}
    assert re.match(r"PDMS \d\.\d{3} -> \d\.\d{3} ", lines[1])
    assert lines[2].startswith("(8, 3) ")


def test_constant_velocity_example(tmp_path):
    out = tmp_path / "cv.png"
    p = subprocess.run([sys.executable, str(SOURCE_DIR / "examples" / "python" / "constant_velocity.py"), "--limit",
                        "6", "--out", str(out)], cwd=tmp_path, env=python_env(), capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    summary = [line for line in p.stdout.splitlines() if line.startswith("6 scenes: mean PDMS")]
    assert summary, p.stdout
    raw, refined = map(float, re.findall(r"(\d\.\d{4}) raw -> (\d\.\d{4}) refined", summary[0])[0])
    assert 0.0 <= raw <= 1.0 and 0.0 <= refined <= 1.0
    assert out.stat().st_size > 10000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
