"""Prometheus metrics of one app: requests by route and status, latency of requests and of each
pipeline stage, requests in flight, and which bundle is served (names after the Prometheus
conventions: base units, `_total` counters)."""

from __future__ import annotations

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    Info,
    generate_latest,
)

# Request latency from 5 ms to 10 s; the pipeline's stages from 0.5 ms to 5 s.
REQUEST_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0, 2.5, 5.0, 10.0)
STAGE_BUCKETS_S = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 5.0)
UNMATCHED_ROUTE = "unmatched"  # 404s are counted under one label, not one per path


class Metrics:
    """The app's collectors, in a registry of its own (two apps in one process do not mix)."""

    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "garment_http_requests_total", "HTTP requests answered, by route and status.",
            ("route", "method", "status"), registry=self.registry,
        )  # fmt: skip
        self.request_seconds = Histogram(
            "garment_http_request_duration_seconds", "Time from request to answer, by route.",
            ("route",), buckets=REQUEST_BUCKETS_S, registry=self.registry,
        )  # fmt: skip
        self.in_flight = Gauge(
            "garment_http_requests_in_flight", "Requests being answered now.",
            registry=self.registry,
        )  # fmt: skip
        self.stage_seconds = Histogram(
            "garment_pipeline_stage_duration_seconds", "Time spent in each pipeline stage.",
            ("stage",), buckets=STAGE_BUCKETS_S, registry=self.registry,
        )  # fmt: skip
        self.abstained = Counter(
            "garment_abstentions_total", "Answers below the request's confidence_threshold.",
            registry=self.registry,
        )  # fmt: skip
        self.sessions_open = Gauge(
            "garment_sessions_open", "Sessions open now (POST /v1/sessions).",
            registry=self.registry,
        )  # fmt: skip
        self.model = Info("garment_model", "The bundle being served.", registry=self.registry)

    def observe_request(self, route: str, method: str, status: int, seconds: float) -> None:
        self.requests.labels(route, method, str(status)).inc()
        self.request_seconds.labels(route).observe(seconds)

    def observe_stages(self, stage_ms: dict[str, float]) -> None:
        for stage, ms in stage_ms.items():
            if stage != "total":
                self.stage_seconds.labels(stage).observe(ms / 1000.0)

    def exposition(self) -> bytes:
        """The text exposition format of every collector."""
        return generate_latest(self.registry)
