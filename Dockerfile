# BEAC console: the server, the browser console and the patches.
#   docker build -t beac-console .
#   docker run --rm -p 8000:8000 -v beac-jobs:/data -e BEAC_API_KEY=<16+ characters> beac-console
# The job endpoints (batch runs, sweeps) need the X-API-Key header once the server binds
# beyond loopback, as it does here; without BEAC_API_KEY they stay off (the console works).
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    BEAC_HOST=0.0.0.0 \
    BEAC_PORT=8000 \
    BEAC_STORE_DIR=/data/jobs

# Debian's chromium and fonts: the report renderer (kaleido) drives them headless
RUN apt-get update \
    && apt-get install -y --no-install-recommends chromium fonts-dejavu-core \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY server ./server
COPY patches ./patches
COPY web ./web

# the package as pyproject.toml states it, then its compiled kernel warmed up once
RUN pip install --no-cache-dir -e . \
    && python -m beac.cli run fig06_mass_spring --until 1 > /dev/null

RUN useradd --create-home --uid 10001 beac \
    && mkdir -p /data/jobs && chown -R 10001 /data
USER 10001
# the job store (SQLite and result arrays) survives the container
VOLUME ["/data"]

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request, sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]
CMD ["beac", "serve", "--host", "0.0.0.0"]
