# The dnmpc image: one image for the supervisor and every agent (`dnmpc supervisor|agent ...`).
# Build from the checkout's root (docker compose does this for you):
#   docker build -f deploy/Dockerfile -t dnmpc:0.1.0 --build-arg TORCH_INDEX_URL=<PyTorch's CPU wheel index> .
# Without TORCH_INDEX_URL pip takes torch 2.13.0 from the default index, a multi-GB CUDA build.

# The run's envelope is a C extension (bus/_envelope.c, decisions D99) and the slim image has no compiler:
# this stage adds gcc and the C library's headers, builds dnmpc's wheel, and only the wheel leaves it, so
# the image that runs has no compiler in it.
FROM python:3.11.11-slim-bookworm AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY bus bus
COPY agents agents
COPY supervisor supervisor
COPY benchmarks benchmarks
COPY dnmpc dnmpc
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11.11-slim-bookworm

ARG TORCH_INDEX_URL=""
# iproute2: tc/netem for the NET_ADMIN variant (docker-compose.netem.yml)
RUN apt-get update \
    && apt-get install -y --no-install-recommends iproute2 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 10001 dnmpc

WORKDIR /dnmpc
COPY constraints.txt ./
COPY --from=build /wheels /wheels
COPY scenarios scenarios
COPY deploy/netem-entrypoint.sh deploy/netem-entrypoint.sh
# Every version pinned: direct dependencies in the wheel's metadata (pyproject.toml), the rest in constraints.txt.
RUN pip install --no-cache-dir ${TORCH_INDEX_URL:+--extra-index-url "$TORCH_INDEX_URL"} -c constraints.txt \
        /wheels/dnmpc-*.whl \
    && rm -rf /wheels \
    && mkdir -p /runs && chown dnmpc:dnmpc /runs

USER dnmpc
ENV PYTHONUNBUFFERED=1
EXPOSE 7447
CMD ["dnmpc", "--help"]
