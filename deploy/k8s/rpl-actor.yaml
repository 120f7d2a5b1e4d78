# The actors: a Deployment of vehicle groups, scaled with
#   kubectl -n rpl scale deployment rpl-actor --replicas=N
# Each pod names its vehicles after its pod name (actor_id: auto in the ConfigMap's actor.yaml;
# pod names such as rpl-actor-7d4b9c8f6-x2k9p are well under 40 bytes). No Service: the actors
# serve nothing but metrics, which Prometheus finds through the pod annotations.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: rpl-actor
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-actor
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  replicas: 3
  selector:
    matchLabels:
      app.kubernetes.io/name: rpl-actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rpl-actor
        app.kubernetes.io/part-of: rpl-powertrain
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM: the actor flushes its experience to the replay service.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      initContainers:
        # Cyclone DDS resolves its peer (rpl-replay-dds) once, at start: wait until the replay
        # service serves, so that the name resolves to the replay pod.
        - name: wait-for-replay
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["sh", "-c", "until rpl health --grpc rpl-replay:50051; do sleep 2; done"]
      containers:
        - name: rpl-actor
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["rpl-actor", "--config", "/etc/rpl/actor.yaml"]
          env:
            - name: CYCLONEDDS_URI
              value: file:///etc/rpl/cyclonedds.xml
          ports:
            - name: metrics
              containerPort: 9464
              protocol: TCP
          readinessProbe:
            httpGet:
              path: /metrics
              port: metrics
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /metrics
              port: metrics
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
          volumeMounts:
            - name: config
              mountPath: /etc/rpl
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: rpl-config
