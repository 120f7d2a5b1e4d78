# The learner: one StatefulSet pod with a persistent volume for its out_dir (checkpoint/,
# restored on restart, and policy_versions/), the ClusterIP Service the actors watch
# (rpl-learner:50052), rpl-policy-api, the PolicyService for vehicles outside the cluster, and
# the headless Service rpl-learner-pods that governs the StatefulSet.
apiVersion: v1
kind: Service
metadata:
  name: rpl-learner
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: rpl-learner
  ports:
    - name: policy
      port: 50052
      targetPort: policy
      protocol: TCP
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP
---
# The vehicles' endpoint: the PolicyService (gRPC, plaintext) behind a load balancer.
apiVersion: v1
kind: Service
metadata:
  name: rpl-policy-api
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  type: LoadBalancer
  selector:
    app.kubernetes.io/name: rpl-learner
  ports:
    - name: policy
      port: 50052
      targetPort: policy
      protocol: TCP
---
# The StatefulSet's governing Service (headless): the pod's stable DNS name
# rpl-learner-0.rpl-learner-pods.
apiVersion: v1
kind: Service
metadata:
  name: rpl-learner-pods
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: rpl-learner
  ports:
    - name: policy
      port: 50052
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rpl-learner
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  serviceName: rpl-learner-pods
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rpl-learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rpl-learner
        app.kubernetes.io/part-of: rpl-powertrain
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM: the update in progress finishes and a checkpoint is written.
      terminationGracePeriodSeconds: 120
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: rpl-learner
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["rpl-learner", "--config", "/etc/rpl/learner.yaml"]
          env:
            - name: CYCLONEDDS_URI
              value: file:///etc/rpl/cyclonedds.xml
          ports:
            - name: policy
              containerPort: 50052
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          readinessProbe:
            grpc:
              port: 50052
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /metrics
              port: metrics
            initialDelaySeconds: 60
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
          volumeMounts:
            - name: config
              mountPath: /etc/rpl
              readOnly: true
            - name: data
              mountPath: /var/lib/rpl/learner
      volumes:
        - name: config
          configMap:
            name: rpl-config
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 5Gi
