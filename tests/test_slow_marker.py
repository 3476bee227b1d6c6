"""The conftest hook that enforces the slow marker: an unmarked test over the threshold fails."""
from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

from helpers import ENV


def test_unmarked_slow_tests_fail(tmp_path):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_sleepers.py").write_text(textwrap.dedent("""
        import time
        import pytest

        def test_quick():
            pass

        def test_slow_but_unmarked():
            time.sleep(1.0)

        @pytest.mark.slow
        def test_slow_and_marked():
            time.sleep(1.0)
    """))
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "markers=slow: slow",
                        str(tmp_path)], cwd=tmp_path, env={**ENV, "THREADS_SLOW_THRESHOLD_S": "0.5"},
                       capture_output=True, text=True, timeout=120)
    assert "1 failed, 2 passed" in p.stdout, p.stdout
    assert "test_slow_but_unmarked took" in p.stdout and "not marked @pytest.mark.slow" in p.stdout
