import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def exported_policy(tmp_path_factory):
    """models/mine-v1 exported once per test session (ONNX + manifest), for the deploy tests."""
    pytest.importorskip("onnxruntime")
    from pathlib import Path

    from deploy.export import export
    out = tmp_path_factory.mktemp("exported-mine-v1")
    export(Path(__file__).resolve().parents[1] / "models" / "mine-v1", out, parity_observations=500)
    return out
