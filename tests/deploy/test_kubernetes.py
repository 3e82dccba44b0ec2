"""The Kubernetes manifest: probes on the app's real routes, non-root and read-only, scaled and
protected against voluntary disruption."""

from __future__ import annotations

import copy
import json

import kubernetes_validate
import pytest
import yaml
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.settings import Settings
from tests.conftest import REPO


def _docs() -> dict[str, dict]:
    docs = list(yaml.safe_load_all((REPO / "deploy" / "kubernetes.yaml").read_text()))
    return {d["kind"]: d for d in docs}


def test_the_probes_hit_routes_that_answer_and_the_port_is_the_apps(tiny_bundle):
    pod = _docs()["Deployment"]["spec"]["template"]["spec"]
    (container,) = pod["containers"]
    paths = [container[p]["httpGet"]["path"] for p in ("livenessProbe", "readinessProbe")]
    assert paths == ["/v2/health/live", "/v2/health/ready"]
    assert container["ports"][0]["containerPort"] == Settings().port
    with TestClient(create_app(Settings(bundle_dir=tiny_bundle))) as client:
        assert all(client.get(p).status_code == 200 for p in paths)


def test_the_container_runs_as_nobody_on_a_read_only_root_with_only_tmp_writable():
    pod = _docs()["Deployment"]["spec"]["template"]["spec"]
    (container,) = pod["containers"]
    assert pod["securityContext"]["runAsNonRoot"] is True
    assert pod["securityContext"]["runAsUser"] != 0
    sc = container["securityContext"]
    assert sc["readOnlyRootFilesystem"] is True and sc["allowPrivilegeEscalation"] is False
    assert sc["capabilities"]["drop"] == ["ALL"]
    mounts = {m["mountPath"]: m["name"] for m in container["volumeMounts"]}
    assert mounts == {"/tmp": "tmp"}
    (volume,) = pod["volumes"]
    assert volume["name"] == "tmp" and "sizeLimit" in volume["emptyDir"]


def test_the_autoscaler_and_the_disruption_budget_select_the_deployment():
    docs = _docs()
    deployment = docs["Deployment"]
    labels = deployment["spec"]["template"]["metadata"]["labels"]
    assert deployment["spec"]["selector"]["matchLabels"] == labels
    hpa = docs["HorizontalPodAutoscaler"]["spec"]
    assert hpa["scaleTargetRef"]["name"] == deployment["metadata"]["name"]
    assert hpa["minReplicas"] >= 1 and hpa["maxReplicas"] > hpa["minReplicas"]
    assert docs["PodDisruptionBudget"]["spec"]["selector"]["matchLabels"] == labels
    assert docs["Service"]["spec"]["selector"] == labels


# The oldest Kubernetes release still in common managed service and the newest one the schemas
# know; every document must be valid in both, with unknown fields refused (strict).
KUBERNETES_VERSIONS = ("1.29.0", "1.37.0")


def test_every_document_is_valid_against_the_kubernetes_openapi_schemas():
    docs = list(yaml.safe_load_all((REPO / "deploy" / "kubernetes.yaml").read_text()))
    assert {d["kind"] for d in docs} == {
        "Deployment",
        "Service",
        "HorizontalPodAutoscaler",
        "PodDisruptionBudget",
    }
    for version in KUBERNETES_VERSIONS:
        for doc in docs:
            kubernetes_validate.validate(doc, version, strict=True)


def test_the_schema_check_refuses_a_mistyped_field_and_an_unknown_one():
    deployment = _docs()["Deployment"]
    mistyped = copy.deepcopy(deployment)
    mistyped["spec"]["replicas"] = "two"
    misspelt = copy.deepcopy(deployment)
    misspelt["spec"]["template"]["spec"]["containers"][0]["readinesProbe"] = {}
    for broken in (mistyped, misspelt):
        with pytest.raises(kubernetes_validate.ValidationError):
            kubernetes_validate.validate(broken, KUBERNETES_VERSIONS[-1], strict=True)


def _mib(quantity: str) -> float:
    units = {"Ki": 1 / 1024, "Mi": 1.0, "Gi": 1024.0}
    for suffix, factor in units.items():
        if quantity.endswith(suffix):
            return float(quantity[: -len(suffix)]) * factor
    return float(quantity) / 2**20


def test_memory_is_sized_from_the_measured_rss_of_the_soak_run():
    """Request at least the RSS seen under 10 clients after the warm-up, limit at least 1.5x its
    peak (reports/soak.json, `benchmarks/soak.py`), and neither wasteful (within 3x)."""
    soak = json.loads((REPO / "reports" / "soak.json").read_text())["rss_mb"]
    pod = _docs()["Deployment"]["spec"]["template"]["spec"]
    resources = pod["containers"][0]["resources"]
    request, limit = _mib(resources["requests"]["memory"]), _mib(resources["limits"]["memory"])
    # /proc's VmRSS is in KiB, so the soak's figures are MiB.
    assert request >= soak["after_warm_up_max"]
    assert limit >= 1.5 * soak["peak"]
    assert limit <= 3 * soak["peak"] and request <= limit
