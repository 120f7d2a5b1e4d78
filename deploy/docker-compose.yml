# The distributed system on one Docker host, over mutual TLS with signed policy versions:
#   docker compose -f deploy/docker-compose.yml up --build
# rpl-pki (one-shot: the fleet's dev CA, certificates and policy signing key, compose/pki.sh,
# into volumes that the others mount read-only), rpl-replay (DDS experience ingest + gRPC
# ReplayService), rpl-learner (samples the replay, serves the PolicyService, signs every
# version), three rpl-actor groups of simulated trucks (rpl-actor-0..2: each its own host name,
# actor id and certificate), Prometheus scraping all of them and Grafana with the fleet
# dashboard. See deploy/README.md.
x-rpl-service: &rpl-service
  # One image for the services (deploy/Dockerfile); the build is cached after the first.
  image: rpl-powertrain:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  environment:
    CYCLONEDDS_URI: file:///etc/rpl/cyclonedds.xml
  networks: [rpl]
  # SIGTERM: the actors flush their experience, the learner and the replay checkpoint.
  stop_grace_period: 60s

# A vehicle group: the actor services below differ only in their host name (= actor id, the
# identity of their certificate) and their own certificate volume. To add one, copy a service,
# name it rpl-actor-N with hostname rpl-actor-N and volume rpl-tls-rpl-actor-N, add the id to
# rpl-pki's RPL_ACTOR_IDS and the volume to rpl-pki's mounts (a CA made before needs
# `docker compose down -v` or its own certificate for the new id).
x-rpl-actor: &rpl-actor
  <<: *rpl-service
  command: ["rpl-actor", "--config", "/etc/rpl/actor.yaml"]
  depends_on:
    rpl-pki:
      condition: service_completed_successfully
    rpl-replay:
      condition: service_healthy
    rpl-learner:
      condition: service_started
  # No published ports. Prometheus finds every actor by the shared alias rpl-actor
  # (prometheus.yml).
  expose: ["9464"]
  healthcheck:
    test: ["CMD", "rpl", "health", "--metrics", "127.0.0.1:9464"]
    interval: 10s
    timeout: 5s
    retries: 3
    start_period: 30s

services:
  # One-shot, before every other rpl service: the CA and certificates (`rpl certs`) and the
  # policy signing key (`rpl keygen`), made on the first run and kept on rpl-pki (which only
  # this service mounts: the CA key stays there), and each service's share copied into its
  # volume. Runs as root to own the fresh volumes, hands the files to uid 10001 (mode 0600).
  rpl-pki:
    <<: *rpl-service
    command: ["sh", "/etc/rpl/pki.sh", "/var/lib/rpl/pki", "/var/lib/rpl/out"]
    user: "0:0"
    restart: "no"
    environment:
      RPL_FLEET: rpl
      RPL_ACTOR_IDS: rpl-actor-0,rpl-actor-1,rpl-actor-2
    volumes:
      - ./compose/pki.sh:/etc/rpl/pki.sh:ro
      - rpl-pki:/var/lib/rpl/pki
      - rpl-tls-servers:/var/lib/rpl/out/servers
      - rpl-signing-key:/var/lib/rpl/out/signing
      - rpl-tls-rpl-actor-0:/var/lib/rpl/out/rpl-actor-0
      - rpl-tls-rpl-actor-1:/var/lib/rpl/out/rpl-actor-1
      - rpl-tls-rpl-actor-2:/var/lib/rpl/out/rpl-actor-2

  rpl-replay:
    <<: *rpl-service
    command: ["rpl-replay", "--config", "/etc/rpl/replay.yaml"]
    volumes:
      - ./compose/replay.yaml:/etc/rpl/replay.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
      - rpl-replay-data:/var/lib/rpl/replay
      - rpl-tls-servers:/var/lib/rpl/tls:ro
    depends_on:
      rpl-pki:
        condition: service_completed_successfully
    networks:
      rpl:
        # The DDS peer name in compose/cyclonedds.xml (a headless Service in deploy/k8s/).
        aliases: [rpl-replay-dds]
    expose: ["50051", "9464"]
    ports:
      - "50051:50051"   # ReplayService (gRPC)
    healthcheck:
      test: ["CMD", "rpl", "health", "--grpc", "127.0.0.1:50051", "--metrics", "127.0.0.1:9464",
             "--tls-ca", "/var/lib/rpl/tls/ca.crt", "--tls-cert", "/var/lib/rpl/tls/operator.crt",
             "--tls-key", "/var/lib/rpl/tls/operator.key"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30s

  rpl-learner:
    <<: *rpl-service
    command: ["rpl-learner", "--config", "/etc/rpl/learner.yaml"]
    volumes:
      - ./compose/learner.yaml:/etc/rpl/learner.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
      - rpl-learner-data:/var/lib/rpl/learner
      - rpl-tls-servers:/var/lib/rpl/tls:ro
      - rpl-signing-key:/var/lib/rpl/signing:ro
    depends_on:
      rpl-pki:
        condition: service_completed_successfully
      rpl-replay:
        condition: service_healthy
    expose: ["50052", "9464"]
    ports:
      - "50052:50052"   # PolicyService (gRPC): the vehicles' endpoint
    healthcheck:
      test: ["CMD", "rpl", "health", "--grpc", "127.0.0.1:50052", "--metrics", "127.0.0.1:9464",
             "--tls-ca", "/var/lib/rpl/tls/ca.crt", "--tls-cert", "/var/lib/rpl/tls/operator.crt",
             "--tls-key", "/var/lib/rpl/tls/operator.key"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 60s

  rpl-actor-0:
    <<: *rpl-actor
    hostname: rpl-actor-0
    networks:
      rpl:
        aliases: [rpl-actor]
    volumes:
      - ./compose/actor.yaml:/etc/rpl/actor.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
      - rpl-tls-rpl-actor-0:/var/lib/rpl/tls:ro

  rpl-actor-1:
    <<: *rpl-actor
    hostname: rpl-actor-1
    networks:
      rpl:
        aliases: [rpl-actor]
    volumes:
      - ./compose/actor.yaml:/etc/rpl/actor.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
      - rpl-tls-rpl-actor-1:/var/lib/rpl/tls:ro

  rpl-actor-2:
    <<: *rpl-actor
    hostname: rpl-actor-2
    networks:
      rpl:
        aliases: [rpl-actor]
    volumes:
      - ./compose/actor.yaml:/etc/rpl/actor.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
      - rpl-tls-rpl-actor-2:/var/lib/rpl/tls:ro

  prometheus:
    image: prom/prometheus:v2.53.0
    restart: unless-stopped
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --storage.tsdb.retention.time=15d
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - prometheus-data:/prometheus
    networks: [rpl]
    ports:
      - "9090:9090"
    depends_on:
      - rpl-replay
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9090/-/ready"]
      interval: 10s
      timeout: 5s
      retries: 3

  grafana:
    image: grafana/grafana:10.4.2
    restart: unless-stopped
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      # The dashboards (dashboards/rpl-fleet.json), loaded by provisioning/dashboards/rpl.yaml.
      - ../dashboards:/etc/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    networks: [rpl]
    ports:
      - "3000:3000"
    depends_on:
      - prometheus

networks:
  rpl: {}

volumes:
  rpl-replay-data: {}
  rpl-learner-data: {}
  # The PKI (rpl-pki only) and each service's share of it (see rpl-pki).
  rpl-pki: {}
  rpl-tls-servers: {}
  rpl-signing-key: {}
  rpl-tls-rpl-actor-0: {}
  rpl-tls-rpl-actor-1: {}
  rpl-tls-rpl-actor-2: {}
  prometheus-data: {}
  grafana-data: {}
