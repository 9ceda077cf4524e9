# One image for every role (server, searcher, target), built in two stages and offline: the wheels in
# docker/wheels/ are downloaded on the host by docker/build.sh, so the build needs no network.
# - builder (BUILD_BASE, with C and C++ compilers): the venv from the wheels and the kernels compiled ahead of time
#   for x86-64-v3 and v2 (mts build-kernels --portable, common/kernels/compiled.py); then what no role runs goes:
#   numba and llvmlite (they only compile), rerun's viewer binary rerun_cli (a role writes its recording part
#   with rerun-sdk's Python part; the host merges and views), pip's caches, the symbol tables of the largest
#   libraries (not of the wheels' *.libs: auditwheel's patched files break when stripped).
# - run (BASE): Python, and the builder's /opt/mts. The wheels stay in the builder's layers.
# Its size and a container's start: docs/performance.md, "The image".
ARG BASE=python:3.11-slim
ARG BUILD_BASE=python:3.11
FROM ${BUILD_BASE} AS builder
COPY wheels /tmp/wheels
RUN python3 -m venv /opt/mts \
 && /opt/mts/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheels mts \
 && MTS_KERNEL_DIR=/opt/mts/kernels /opt/mts/bin/mts build-kernels --portable --quiet \
 && /opt/mts/bin/pip uninstall --no-cache-dir -y -q numba llvmlite \
 && cd /opt/mts/lib/python3*/site-packages \
 && rm -rf rerun_cli pyarrow/tests pyarrow/include /opt/mts/kernels/.build.lock \
 && find rerun_bindings zenoh pyarrow -name '*.so*' -type f -exec strip --strip-unneeded {} + \
 && MTS_KERNEL_DIR=/opt/mts/kernels /opt/mts/bin/python -c "import sys, zenoh, pyarrow.compute, rerun, searcher.main; \
    from common.kernels import compiled; assert compiled.KIND == 'aot' and 'numba' not in sys.modules"

FROM ${BASE}
COPY --from=builder /opt/mts /opt/mts
ENV PATH=/opt/mts/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    MTS_CACHE_DIR=/cache \
    MTS_KERNEL_DIR=/opt/mts/kernels
WORKDIR /work
