# One image for every role (server, searcher, target). Built offline: the wheels in
# docker/wheels/ are downloaded on the host by docker/build.sh, so the build needs no network.
ARG BASE=python:3.11-slim
FROM ${BASE}
COPY wheels /tmp/wheels
RUN python3 -m venv /opt/mts \
 && /opt/mts/bin/pip install --no-index --find-links /tmp/wheels mts \
 && rm -rf /tmp/wheels \
 && /opt/mts/bin/python -c "from common.runtime.warmup import warm_up; warm_up()"
ENV PATH=/opt/mts/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    MTS_CACHE_DIR=/cache
WORKDIR /work
