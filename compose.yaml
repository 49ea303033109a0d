# BEAC console for a department: the console server, a Dask scheduler and two Dask
# workers, all from the one image (so every worker runs the server's exact engine and
# loads the kernel compiled into the image).
#
#   export BEAC_API_KEY="$(openssl rand -hex 16)"     # the job endpoints' admin key
#   docker compose up -d --build                      # or: podman-compose up -d
#   curl -s -H "X-API-Key: $BEAC_API_KEY" http://127.0.0.1:8000/api/sweeps
#
# Sweeps and batch runs posted to the server run on the workers; a worker that dies
# mid-sweep loses no point (its tasks go to the other).  Add workers by copying a worker
# service (one engine thread each; give a many-core host `--nworkers N`).  The server is
# published on loopback only: put a TLS reverse proxy in front of it (README,
# "Deploying for a department") and add the name it is reached by to BEAC_ALLOWED_HOSTS.
name: beac

x-image: &image
  image: ${BEAC_IMAGE:-beac-console}
  restart: unless-stopped

# Dask as a batch cluster without its dashboard (the services run --no-dashboard): no
# statistical profiler on the workers (it samples their stacks every 10 ms for the
# dashboard), and the event-loop and system checks every 1 s and 5 s, not every 20 and
# 500 ms. At Dask's defaults a cluster of two workers takes 10 % of a core between its
# processes while it is idle, and so 3.5 % (bench/sweep.py configures its clusters from
# these lines).
x-dask-env: &dask-env
  DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED: "False"
  DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL: 1s
  DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL: 5s

services:
  server:
    <<: *image
    build: .
    command: ["beac", "serve"]
    environment:
      <<: *dask-env
      BEAC_HOST: 0.0.0.0
      BEAC_PORT: "8000"
      BEAC_API_KEY: ${BEAC_API_KEY:?set BEAC_API_KEY to a key of 16 or more characters}
      BEAC_DASK_ADDRESS: tcp://scheduler:8786
      # the names the server answers to besides loopback: its service name (other
      # containers), and the public name the reverse proxy passes on
      BEAC_ALLOWED_HOSTS: server,${BEAC_PUBLIC_HOST:-localhost}
      BEAC_MAX_SESSIONS: "32"
      BEAC_MAX_ACTIVE_JOBS: "8"
      BEAC_MAX_SWEEP_POINTS: "20000"
      # the job store (the beac-jobs volume): past this, the oldest finished jobs go
      BEAC_MAX_STORE_BYTES: "1073741824"
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - beac-jobs:/data
    depends_on:
      - scheduler

  scheduler:
    <<: *image
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    environment: *dask-env
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 8786), 4).close()"]
      interval: 30s
      timeout: 5s

  worker-1:
    <<: *image
    command: ["dask", "worker", "tcp://scheduler:8786", "--name", "worker-1",
              "--nthreads", "1", "--no-dashboard"]
    environment: *dask-env
    healthcheck:
      test: ["NONE"]
    depends_on:
      - scheduler

  worker-2:
    <<: *image
    command: ["dask", "worker", "tcp://scheduler:8786", "--name", "worker-2",
              "--nthreads", "1", "--no-dashboard"]
    environment: *dask-env
    healthcheck:
      test: ["NONE"]
    depends_on:
      - scheduler

volumes:
  beac-jobs:
