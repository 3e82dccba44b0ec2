# The inference service only: no torch, no training code paths are exercised.
FROM python:3.11-slim-bookworm
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 libgomp1 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY service ./service
COPY model_export ./model_export
RUN pip install --no-cache-dir .
COPY bundles ./bundles
ENV GARMENT_HOST=0.0.0.0 GARMENT_PORT=8000 GARMENT_BUNDLE_DIR=/app/bundles/default MALLOC_ARENA_MAX=2 \
    NUMBA_CACHE_DIR=/app/.numba-cache
# The compiled kernels (segmentation, TSDF, surface points) built once here by the service's own
# warm-up and loaded at every start: ready about 1 s after the imports instead of 9-10 s, RSS
# lower (`service/pipeline/compiled.py`). Under a read-only root filesystem numba skips this
# folder and compiles under $HOME (the manifest's /tmp) at the first start instead.
RUN python -c "from pathlib import Path; from service.bundle import load_bundle; \
from service.warmup import warm_up; warm_up(load_bundle(Path('/app/bundles/default')))" \
 && chown -R nobody /app/.numba-cache
EXPOSE 8000
USER nobody
HEALTHCHECK --interval=10s --timeout=3s CMD python -c "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/v2/health/ready').status!=200)"
CMD ["python", "-m", "service"]
