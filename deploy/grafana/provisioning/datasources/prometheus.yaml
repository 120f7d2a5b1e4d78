# Grafana's Prometheus datasource: the compose fleet's Prometheus (deploy/docker-compose.yml).
# Dashboards refer to it by uid "prometheus".
apiVersion: 1
datasources:
  - name: Prometheus
    uid: prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 5s
