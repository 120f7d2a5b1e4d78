# The replay service: one StatefulSet pod with a persistent volume for the table's checkpoint
# (restored on restart), the ClusterIP Service the learner samples (rpl-replay:50051), and the
# headless Service rpl-replay-dds that resolves to the pod's own IP: the DDS peer of every actor
# (cyclonedds.xml in the ConfigMap rpl-config).
apiVersion: v1
kind: Service
metadata:
  name: rpl-replay
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-replay
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: rpl-replay
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP
---
apiVersion: v1
kind: Service
metadata:
  name: rpl-replay-dds
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-replay
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  clusterIP: None
  # The name resolves as soon as the pod has an IP, before it is ready: the actors' DDS
  # participants resolve their peer once, at start.
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: rpl-replay
  ports:
    # DDS over UDP, domain 0 (7400 + 250 * domain): SPDP unicast 7410 + 2 * participant index,
    # user data 7411 + 2 * index. Listed for documentation; a headless Service forwards nothing.
    - name: dds-spdp
      port: 7410
      protocol: UDP
    - name: dds-data
      port: 7411
      protocol: UDP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rpl-replay
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-replay
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  serviceName: rpl-replay-dds
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rpl-replay
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rpl-replay
        app.kubernetes.io/part-of: rpl-powertrain
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM: the replay service checkpoints its table before exiting.
      terminationGracePeriodSeconds: 120
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: rpl-replay
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["rpl-replay", "--config", "/etc/rpl/replay.yaml"]
          env:
            - name: CYCLONEDDS_URI
              value: file:///etc/rpl/cyclonedds.xml
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # The kubelet's own gRPC probe cannot present a client certificate: `rpl health` over
          # mutual TLS with the operator certificate.
          readinessProbe:
            exec:
              command: ["rpl", "health", "--grpc", "127.0.0.1:50051", "--tls-ca",
                        "/var/lib/rpl/tls/ca.crt", "--tls-cert", "/var/lib/rpl/tls/operator.crt",
                        "--tls-key", "/var/lib/rpl/tls/operator.key"]
            periodSeconds: 10
            timeoutSeconds: 5
          livenessProbe:
            httpGet:
              path: /metrics
              port: metrics
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: 500m
              memory: 1Gi
          volumeMounts:
            - name: config
              mountPath: /etc/rpl
              readOnly: true
            - name: data
              mountPath: /var/lib/rpl/replay
            - name: tls
              mountPath: /var/lib/rpl/tls
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: rpl-config
        # ca.crt, server.*, learner.*, operator.* (kustomization.yaml's secretGenerator).
        - name: tls
          secret:
            secretName: rpl-tls-servers
            defaultMode: 0440
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
