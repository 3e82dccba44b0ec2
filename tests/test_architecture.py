import subprocess
import sys

from tests.conftest import REPO


def _imported_roots(modules: str, roots: tuple[str, ...]) -> list[str]:
    """Top-level packages among `roots` that importing `modules` pulls in, in a fresh process."""
    code = (
        f"import sys, {modules};"
        f"print(','.join(m for m in sys.modules if m.split('.')[0] in {roots!r}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    return [m for m in out.stdout.strip().split(",") if m]


def test_service_never_imports_torch_or_model_export():
    modules = "service.api.app, service.pipeline.flow, service.__main__"
    assert _imported_roots(modules, ("torch", "model_export")) == []


def test_pipeline_modules_import_nothing_of_the_web_layer():
    modules = "service.pipeline.flow, service.bundle"
    assert _imported_roots(modules, ("fastapi", "starlette", "uvicorn")) == []
