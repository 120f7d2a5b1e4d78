# The distributed system on one Docker host:
#   docker compose -f deploy/docker-compose.yml up --build --scale rpl-actor=3
# rpl-replay (DDS experience ingest + gRPC ReplayService), rpl-learner (samples the replay,
# serves the PolicyService), N rpl-actor groups of simulated trucks (each replica names its
# vehicles after its container's host name: actor_id auto), Prometheus scraping all of them and
# Grafana with the fleet dashboard. See deploy/README.md.
x-rpl-service: &rpl-service
  # One image for the three services (deploy/Dockerfile); the build is cached after the first.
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

services:
  rpl-replay:
    <<: *rpl-service
    command: ["rpl-replay", "--config", "/etc/rpl/replay.yaml"]
    volumes:
      - ./compose/replay.yaml:/etc/rpl/replay.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
      - rpl-replay-data:/var/lib/rpl/replay
    networks:
      rpl:
        # The DDS peer name in compose/cyclonedds.xml (a headless Service in deploy/k8s/).
        aliases: [rpl-replay-dds]
    expose: ["50051", "9464"]
    ports:
      - "50051:50051"   # ReplayService (gRPC)
    healthcheck:
      test: ["CMD", "rpl", "health", "--grpc", "127.0.0.1:50051", "--metrics", "127.0.0.1:9464"]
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
    depends_on:
      rpl-replay:
        condition: service_healthy
    expose: ["50052", "9464"]
    ports:
      - "50052:50052"   # PolicyService (gRPC): the vehicles' endpoint
    healthcheck:
      test: ["CMD", "rpl", "health", "--grpc", "127.0.0.1:50052", "--metrics", "127.0.0.1:9464"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 60s

  rpl-actor:
    <<: *rpl-service
    command: ["rpl-actor", "--config", "/etc/rpl/actor.yaml"]
    volumes:
      - ./compose/actor.yaml:/etc/rpl/actor.yaml:ro
      - ./compose/cyclonedds.xml:/etc/rpl/cyclonedds.xml:ro
    depends_on:
      rpl-replay:
        condition: service_healthy
      rpl-learner:
        condition: service_started
    # No published ports: replicas would clash. Prometheus finds them by DNS (prometheus.yml).
    expose: ["9464"]
    healthcheck:
      test: ["CMD", "rpl", "health", "--metrics", "127.0.0.1:9464"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30s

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
  prometheus-data: {}
  grafana-data: {}
