# One image for every swarmtrack role: router, worldsim, coordinator, agent.
#
#   docker build -t swarmtrack .
#   docker run --rm swarmtrack --help                 # ENTRYPOINT is the `swarm` CLI
#   docker run --rm -p 7447:7447 swarmtrack router --listen tcp/0.0.0.0:7447
#
# docker-compose.yml runs the whole swarm from it; docs/deployment.md has the rest.
#
# No `# syntax=` line: BuildKit would pull that frontend image from a registry, and the
# built-in Dockerfile frontend has all this file uses. The base is a build argument, so a
# daemon that cannot pull can build from a base image it has locally, any Debian-like
# image with Python >= 3.11 and pip (docs/deployment.md, "A base image made locally"):
#
#   docker build --build-arg BASE_IMAGE=swarmtrack-base:bookworm -t swarmtrack .
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_BREAK_SYSTEM_PACKAGES=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib

WORKDIR /app

# 1. Runtime dependencies alone, read from pyproject.toml, so this layer is rebuilt only
#    when they change (not on every source edit). No dev/test extras. `python3 -m pip`
#    and PIP_BREAK_SYSTEM_PACKAGES work on python:3.11-slim and on a Debian base alike
#    (whose system Python refuses a plain pip install, PEP 668).
COPY pyproject.toml /tmp/pyproject.toml
RUN python3 -c "import tomllib; print('\n'.join(tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && python3 -m pip install -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt /tmp/pyproject.toml

# 2. The project itself (.dockerignore keeps tests, logs, certs and caches out).
COPY . /tmp/src
RUN python3 -m pip install --no-deps /tmp/src \
    && rm -rf /tmp/src \
    && swarm --help > /dev/null

# 3. Run as an unprivileged user. /app/logs is where worldsim writes its MCAP log
#    (docker-compose.yml bind-mounts ./logs there); deploy/ configs and certificates,
#    when used, are mounted read-only under /app/deploy.
RUN groupadd --system --gid 10001 swarm \
    && useradd --system --uid 10001 --gid swarm --home-dir /app --no-create-home --shell /usr/sbin/nologin swarm \
    && mkdir -p /app/logs \
    && chown -R swarm:swarm /app
USER swarm:swarm

# zenoh router port (tcp or tls)
EXPOSE 7447

ENTRYPOINT ["swarm"]
CMD ["--help"]
