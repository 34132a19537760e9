# heightcut API + embedded worker. Build: docker build -t heightcut .
# Base image pinned to a patch release; dependencies pinned in requirements.lock
# (python .ci/lock.py) and installed before the source is copied, so a code
# change rebuilds only the last layers.
FROM python:3.11.7-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    HEIGHTCUT_DATA_DIR=/data \
    HEIGHTCUT_HOST=0.0.0.0 \
    HEIGHTCUT_PORT=8000

# libgomp for numba/scipy threads
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY requirements.lock ./
RUN pip install -r requirements.lock

COPY pyproject.toml README.md ./
COPY app ./app
COPY pipeline ./pipeline
COPY segment ./segment
COPY deform ./deform
COPY mold ./mold
# --no-deps: everything is pinned above. Then one small job compiles and caches
# every numba kernel in the image, so the first job of a container does not pay for it.
RUN pip install --no-deps --no-compile . \
    && heightcut run --out /tmp/warm --quiet --directions 30 --restarts 1 \
    && rm -rf /tmp/warm \
    && useradd --create-home --uid 10001 heightcut \
    && mkdir -p /data && chown heightcut:heightcut /data

USER heightcut
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"
CMD ["heightcut", "serve"]
