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
COPY pyproject.toml README.md ./
COPY sim ./sim
COPY db ./db
COPY worker ./worker
COPY service ./service
RUN pip install .

RUN useradd --create-home --uid 10001 graspset && mkdir -p /data && chown graspset /data
USER graspset
WORKDIR /data
# Default store without PostgreSQL: the SQLite file /data/graspset.db; artefacts and caches live in /data too.
ENV GRASPSET_DATA_DIR=/data \
    GRASPSET_CACHE_DIR=/data/cache

EXPOSE 8000
ENTRYPOINT ["graspset"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
