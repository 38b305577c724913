# One image for every graspset role: `serve` (the API), `worker` (an RQ worker), `db upgrade` (migrations).
# Build from the repository root:  docker build -f docker/Dockerfile -t graspset .
# dartpy ships manylinux_2_28 wheels, so a glibc-based image (Debian bookworm) is required (no Alpine).
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# libgl1/libglu1/libxrender1: runtime libraries some dartpy / trimesh wheels link against even when headless.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgl1 libglu1-mesa libxrender1 libgomp1 curl \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# Dependencies first, from pyproject.toml alone: this layer is rebuilt only when the dependency list changes,
# not on every source edit (the ~700 MB of wheels are not downloaded again).
COPY pyproject.toml README.md ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt && rm /tmp/requirements.txt
# Then the sources (see .dockerignore: nothing else enters the build context) and the package without deps.
COPY sim ./sim
COPY db ./db
COPY worker ./worker
COPY service ./service
RUN pip install --no-deps .

RUN useradd --create-home --uid 10001 graspset && mkdir -p /data && chown graspset /data
USER graspset
WORKDIR /data
# Default store without PostgreSQL: the SQLite file /data/graspset.db; artefacts and caches live in /data too.
ENV GRASPSET_DATA_DIR=/data \
    GRASPSET_CACHE_DIR=/data/cache

EXPOSE 8000
ENTRYPOINT ["graspset"]
# 0.0.0.0 inside the container so a published port reaches it; who can reach it is decided where the port is
# published: `docker run -p 127.0.0.1:8000:8000 …` (compose binds 127.0.0.1 unless GRASPSET_API_BIND says otherwise).
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
