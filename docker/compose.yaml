# The swarm under docker compose: the server (zenoh router), N searchers and the target,
# each its own container from the one mts image (build it with: bash docker/build.sh).
#
#   MTS_OUT=$PWD/runs/compose docker-compose -f docker/compose.yaml up \
#       --scale searcher=3 --abort-on-container-exit --exit-code-from server
#
# Configured by environment: MTS_SEARCHERS (searchers.count, must equal --scale searcher=N),
# MTS_SEED, MTS_SET (extra "--set key=value ..." arguments for the server), MTS_RUN_ID,
# MTS_OUT (host folder that receives trace.jsonl, summary.json and every role's part of the Rerun
# recording in recording/: `mts replay MTS_OUT` merges and opens them), MTS_RECORD_ARGS (default
# "--record /out"; set it empty to record nothing), MTS_IMAGE.
# Searchers join without an id: the server hands ids out in order.
version: "3.7"

x-role: &role
  image: ${MTS_IMAGE:-mts:local}
  volumes:
    - mts-cache:/cache
    - ${MTS_OUT:-./runs/compose}:/out
  environment:
    MTS_CACHE_DIR: /cache

services:
  server:
    <<: *role
    command:
      - sh
      - -c
      - >-
        exec mts-server --run-id "${MTS_RUN_ID:-compose}" --listen tcp/0.0.0.0:7447
        --out /out --seed "${MTS_SEED:-0}" --set searchers.count=${MTS_SEARCHERS:-3} ${MTS_SET:-}
        ${MTS_RECORD_ARGS---record /out}

  searcher:
    <<: *role
    depends_on: [server]
    command:
      - sh
      - -c
      - >-
        exec mts-searcher --run-id "${MTS_RUN_ID:-compose}" --connect tcp/server:7447 ${MTS_RECORD_ARGS---record /out}

  target:
    <<: *role
    depends_on: [server]
    command:
      - sh
      - -c
      - >-
        exec mts-target --run-id "${MTS_RUN_ID:-compose}" --connect tcp/server:7447 ${MTS_RECORD_ARGS---record /out}

volumes:
  mts-cache:
