# Loads every dashboard JSON in the repository's dashboards/ directory (dashboards/rpl-fleet.json),
# which deploy/docker-compose.yml mounts read-only at /etc/grafana/dashboards.
apiVersion: 1
providers:
  - name: rpl
    orgId: 1
    folder: rpl-powertrain
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 30
    options:
      path: /etc/grafana/dashboards
      foldersFromFilesStructure: false
