# syntax=docker/dockerfile:1
# One image for every swarmtrack role: router, worldsim, coordinator, agent.
#
#   docker build -t swarmtrack .
#   docker run --rm swarmtrack --help                 # ENTRYPOINT is the `swarm` CLI
#   docker run --rm -p 7447:7447 swarmtrack router --listen tcp/0.0.0.0:7447
#
# docker-compose.yml runs the whole swarm from it; docs/deployment.md has the rest.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib

WORKDIR /app

# 1. Runtime dependencies alone, read from pyproject.toml, so this layer is rebuilt only
#    when they change (not on every source edit). No dev/test extras.
COPY pyproject.toml /tmp/pyproject.toml
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt /tmp/pyproject.toml

# 2. The project itself (.dockerignore keeps tests, logs, certs and caches out).
COPY . /tmp/src
RUN pip install --no-deps /tmp/src \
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
