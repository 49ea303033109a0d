# BEAC console: the server, the browser console and the patches.
#   docker build -t beac-console .
#   docker run --rm -p 8000:8000 -v beac-jobs:/data -e BEAC_API_KEY=<16+ characters> beac-console
# The job endpoints (batch runs, sweeps) need the X-API-Key header once the server binds
# beyond loopback, as it does here; without BEAC_API_KEY they stay off (the console works).
# The same image runs a Dask scheduler and workers: see compose.yaml.
#
# BASE is any Debian bookworm with Python 3.11 and its venv module; CI builds on one it
# makes with debootstrap, since it reaches no image registry.
ARG BASE=python:3.11-slim-bookworm

# --- build: the pinned dependencies (requirements.lock, every file's hash checked) in a
# virtual environment, then the package itself, editable, so that it finds patches/ and
# web/ beside server/ as in a checkout.  Nothing here compiles: every pin has a wheel.
FROM ${BASE} AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
RUN python3 -m venv /opt/venv
COPY requirements.lock /tmp/requirements.lock
RUN /opt/venv/bin/pip install --no-deps --require-hashes -r /tmp/requirements.lock
WORKDIR /app
COPY pyproject.toml README.md ./
COPY server ./server
# what the run stage does not need goes: the installers (pip, setuptools, wheel), the
# packages' own test suites, C headers and type stubs, and llvmlite's symbol table
# (binutils' strip, in this stage only; the wheels' patched libraries are left as they
# are, since stripping breaks them); then bytecode for the modules that the server, a
# run, a report and the Dask scheduler and workers import (the run stage cannot write
# beside them; bytecode for all of it would be 110 MB)
RUN /opt/venv/bin/pip install --no-deps --no-index --no-build-isolation -e . \
    && /opt/venv/bin/pip uninstall -y -q pip setuptools wheel \
    && find /opt/venv -depth -type d \( -name __pycache__ -o -name tests -o -name include \) \
        -exec rm -rf {} + \
    && find /opt/venv -type f \( -name '*.pyi' -o -name '*.pxd' -o -name '*.h' \) -delete \
    && apt-get update && apt-get install -y --no-install-recommends binutils \
    && strip --strip-unneeded /opt/venv/lib/python3.11/site-packages/llvmlite/binding/libllvmlite.so \
    && PYTHONDONTWRITEBYTECODE= /opt/venv/bin/python -c "import beac.cli, beac.api.app, \
        beac.jobs.service, beac.jobs.executor, beac.report.render, beac.report.document, \
        beac.report.figures, beac.analysis.runs, beac.jobs.points, plotly.graph_objects, plotly.io, kaleido, uvicorn, \
        uvicorn.loops.uvloop, uvicorn.protocols.http.httptools_impl, \
        uvicorn.protocols.websockets.websockets_impl, distributed, \
        distributed.cli.dask_scheduler, distributed.cli.dask_worker, dask.cli; \
        beac.api.app.create_app()"

# --- assets: the patch board's layout engine, elkjs, from npm as package-lock.json pins it
# (Debian's node and npm, in this stage only: the run stage takes the one file it serves)
FROM ${BASE} AS assets
RUN apt-get update && apt-get install -y --no-install-recommends nodejs npm
WORKDIR /assets
COPY package.json package-lock.json ./
RUN npm ci --omit=dev --ignore-scripts --no-audit --no-fund --loglevel=error \
    && test -s node_modules/elkjs/lib/elk.bundled.js

# --- run: Debian's headless Chromium and one font (figure and report export), the
# environment, the sources, and numba's kernel compiled once as the server's user
FROM ${BASE}

ENV LANG=C.UTF-8 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH \
    BEAC_HOST=0.0.0.0 \
    BEAC_PORT=8000 \
    BEAC_STORE_DIR=/data/jobs \
    BEAC_CHROMIUM=/usr/bin/chromium-headless-shell

# chromium-common's x11-utils brings Mesa's GL drivers and LLVM (170 MB) that a
# headless shell run with --disable-gpu never loads: they are removed, with Chromium's
# Vulkan validation layer and the translations
RUN apt-get update \
    && apt-get install -y --no-install-recommends chromium-headless-shell fonts-dejavu-core \
    && dpkg --remove --force-depends x11-utils libgl1-mesa-dri libglx-mesa0 libllvm15 libz3-4 \
    && rm -rf /var/lib/apt/lists/* /var/cache/apt/* /var/log/apt /var/log/dpkg.log \
        /usr/share/doc/* /usr/share/man/* /usr/share/locale/* \
        /usr/lib/chromium/libVkLayer_khronos_validation.so \
    && useradd --create-home --uid 10001 --gid 0 beac \
    && mkdir -p /data/jobs && chown -R 10001:0 /data && chmod -R g+rwX /data

COPY --from=build /opt/venv /opt/venv
WORKDIR /app
COPY pyproject.toml README.md ./
COPY server ./server
COPY patches ./patches
COPY web ./web
COPY --from=assets /assets/node_modules/elkjs/lib/elk.bundled.js ./node_modules/elkjs/lib/
COPY --from=assets /assets/node_modules/elkjs/LICENSE.md ./node_modules/elkjs/

# numba caches the kernel beside its source when it can write there, and only then:
# the directory is the server's user's (and group 0's, for a platform that runs the
# image under another uid), and the warm-up runs as that user, so a fresh container
# loads this compiled kernel instead of compiling it again
RUN install -d -o 10001 -g 0 -m 775 /app/server/beac/engine/__pycache__
USER 10001
RUN beac run fig06_mass_spring --until 1 > /dev/null \
    && python -c "from beac.jobs.points import warm; warm()" \
    && ls /app/server/beac/engine/__pycache__/kernel.advance-*.nbi \
          /app/server/beac/engine/__pycache__/kernel.advance_lanes-*.nbi > /dev/null

# the job store (SQLite and result arrays) survives the container
VOLUME ["/data"]

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; url = 'http://127.0.0.1:%s/healthz' % os.environ.get('BEAC_PORT', '8000'); sys.exit(0 if urllib.request.urlopen(url, timeout=4).status == 200 else 1)"]
CMD ["beac", "serve"]
