import subprocess
import sys

from tests.conftest import REPO


def test_service_never_imports_torch_or_model_export():
    code = (
        "import sys, service.app, service.pipeline, service.__main__;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'model_export')];"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_pipeline_modules_import_nothing_of_the_web_layer():
    code = (
        "import sys, service.pipeline, service.bundle;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('fastapi', 'starlette', 'uvicorn')];"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
