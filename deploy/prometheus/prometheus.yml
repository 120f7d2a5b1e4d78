# Prometheus for the compose fleet (deploy/docker-compose.yml). Every rpl process serves its
# metrics on port 9464 inside its container. The job names are those of `rpl fleet up
# --prometheus` (cli/fleet.cc), so the same dashboards and queries work on both.
global:
  scrape_interval: 5s
  evaluation_interval: 15s

scrape_configs:
  - job_name: rpl-replay
    static_configs:
      - targets: ['rpl-replay:9464']

  - job_name: rpl-learner
    static_configs:
      - targets: ['rpl-learner:9464']

  # The actors: every actor service (rpl-actor-0, -1, ...) carries the network alias rpl-actor,
  # which Docker's embedded DNS answers with one A record per container, re-read every
  # refresh_interval, so actors that come and go are scraped without a change here.
  - job_name: rpl-actor
    dns_sd_configs:
      - names: ['rpl-actor']
        type: A
        port: 9464
        refresh_interval: 15s

  - job_name: prometheus
    static_configs:
      - targets: ['127.0.0.1:9090']
