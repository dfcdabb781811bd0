"""The reference's plain client (eclipse-zenoh + protobuf only, code generated fresh from schemas/) gets a
correct reply."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import grpc_tools
from grpc_tools import protoc

ROOT = Path(__file__).resolve().parents[1]


def readme_block(marker: str) -> str:
    text = (ROOT / "docs" / "reference.md").read_text()
    for block in re.findall(r"```python\n(.*?)```", text, flags=re.S):
        if block.startswith(marker):
            return block
    raise AssertionError(f"docs/reference.md has no python block starting with {marker!r}")


def test_plain_client_from_readme(router, service, tmp_path):
    gen = tmp_path / "gen"
    gen.mkdir()
    protos = sorted(str(p.relative_to(ROOT / "schemas")) for p in (ROOT / "schemas" / "wbik" / "v1").glob("*.proto"))
    well_known = Path(grpc_tools.__file__).parent / "_proto"
    assert protoc.main(["protoc", f"-I{ROOT / 'schemas'}", f"-I{well_known}", f"--python_out={gen}", *protos]) == 0
    script = tmp_path / "plain_client.py"
    # Prove the script uses the fresh code, not the project's package.
    script.write_text(
        readme_block("# plain_client.py")
        + "\nassert solve_pb2.__file__.endswith('gen/wbik/v1/solve_pb2.py'), solve_pb2.__file__\n"
    )
    out = subprocess.run([sys.executable, str(script), router], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    status, rid, residual = lines[0].split()
    assert status == "SOLVE_STATUS_CONVERGED" and rid == "plain-1" and float(residual) < 1e-6
    joints = eval(lines[1], {})  # a dict literal printed by the script
    assert len(joints) == 12
    assert all(abs(joints[f"{leg}_thigh_joint"] - 0.9) < 1e-2 for leg in ("FL", "FR", "RL", "RR"))
    assert all(abs(joints[f"{leg}_calf_joint"] + 1.8) < 1e-2 for leg in ("FL", "FR", "RL", "RR"))
