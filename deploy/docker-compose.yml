# Pushback as a cluster: one learner, N actors, and a monitor on demand.
#
#   bash deploy/build.sh                                   # binaries + image, nothing pulled
#   docker-compose -f deploy/docker-compose.yml up -d --scale actor=4
#   docker-compose -f deploy/docker-compose.yml run --rm monitor      # live view
#
# The same file deploys to Swarm: docker stack deploy -c deploy/docker-compose.yml pushback
# (deploy/README.md). Settings come from the environment (defaults below) and the mounted TOML.
version: "3.8"

services:
  learner:
    image: ${PUSHBACK_IMAGE:-pushback:local}
    command:
      - learner
      # All interfaces of the container, which sit on the project's private network only.
      - --listen=0.0.0.0:50051
      - --run=/runs/${PUSHBACK_RUN_NAME:-main}
      - --config=/run/secrets/pushback_config
      - --token-file=/run/secrets/pushback_token
      # Prometheus /metrics on the project network (no host port; deploy/README.md).
      - --metrics-listen=0.0.0.0:9464
    environment:
      PUSHBACK_TASK: ${PUSHBACK_TASK:-ras}
      PUSHBACK_STEPS: ${PUSHBACK_STEPS:-8000000}
      PUSHBACK_MIN_ACTORS: ${PUSHBACK_MIN_ACTORS:-1}
      RUST_LOG: ${RUST_LOG:-info}
    secrets:
      - pushback_token
      - pushback_config
    volumes:
      - runs:/runs
    healthcheck:
      test: ["CMD", "/pushback", "health", "http://127.0.0.1:50051"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 30s
    # A crash or kill restarts it, and it resumes from its newest complete checkpoint; a learner
    # that finished its budget, or was stopped (SIGTERM writes a checkpoint first), exits 0 and
    # stays down. At most 5 restarts in a row (Docker waits 0.1 s, doubling up to a minute,
    # between them), so a learner that cannot start does not spin forever.
    restart: "on-failure:5"
    stop_grace_period: 30s
    deploy:
      replicas: 1
      # Clients resolve the container itself, not a virtual IP: one long-lived HTTP/2
      # connection per client gains nothing from IPVS balancing, and some hosts lack IPVS.
      endpoint_mode: dnsrr
      restart_policy:
        condition: on-failure
        delay: 5s
        max_attempts: 5
        window: 120s
      placement:
        # The run volume is local to a node: keep the learner where its checkpoints are.
        constraints: ["node.role == manager"]

  actor:
    image: ${PUSHBACK_IMAGE:-pushback:local}
    entrypoint: ["/pushback-actor"]
    command:
      - --learner=http://learner:50051
      - --token-file=/run/secrets/pushback_token
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    secrets:
      - pushback_token
    depends_on:
      - learner
    # Actors retry an unreachable learner forever; they exit 0 when training is done.
    restart: on-failure
    deploy:
      replicas: 2
      restart_policy:
        condition: on-failure
        delay: 2s

  monitor:
    image: ${PUSHBACK_IMAGE:-pushback:local}
    # In the entrypoint, so `run --rm monitor --json` adds flags rather than replacing them.
    entrypoint:
      - /pushback
      - monitor
      - --learner=http://learner:50051
      - --token-file=/run/secrets/pushback_token
    command: []
    secrets:
      - pushback_token
    depends_on:
      - learner
    # Without a terminal it logs one line per update (`docker-compose logs -f monitor`);
    # `docker-compose run --rm monitor` gives the live view (add --json for scripts). It ends
    # when the learner goes away and is restarted with it.
    restart: on-failure
    deploy:
      restart_policy:
        condition: on-failure

# The TOML travels as a secret, not a config: docker-compose (v1) ignores `configs`, but both it
# and Swarm mount file secrets, so one file serves both.
secrets:
  pushback_token:
    file: ${PUSHBACK_TOKEN_FILE:-./secrets/token}
  pushback_config:
    file: ${PUSHBACK_CONFIG_FILE:-./pushback.toml}

volumes:
  runs:
