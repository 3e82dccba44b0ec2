# One replica per 2 CPU cores: the service runs fusion and ONNX Runtime on 2 threads.
# Non-root with a read-only root filesystem; /tmp is the one writable place (multipart
# uploads over 1 MB spool there), bounded by its emptyDir size.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: garment-classifier
spec:
  replicas: 1
  selector:
    matchLabels: {app: garment-classifier}
  template:
    metadata:
      labels: {app: garment-classifier}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 65534
        runAsGroup: 65534
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: service
          image: garment-classifier:latest
          ports: [{containerPort: 8000}]
          env:
            - {name: GARMENT_MAX_CONCURRENT_REQUESTS, value: "1"}
            - {name: GARMENT_MAX_BODY_BYTES, value: "268435456"}
            - {name: HOME, value: /tmp}
            - {name: TMPDIR, value: /tmp}
            - {name: MALLOC_ARENA_MAX, value: "2"}  # RSS: reports/soak.json
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}
          resources:
            # Memory from the measured RSS (benchmarks/soak.py, one worker slot): 10 clients for
            # 5 min, at most 419 MiB after the warm-up, peak 419 (reports/soak.json); 4 clients
            # for 2 min, peak 412 (reports/soak_4clients.json); the service drops its libraries'
            # start-up pages after the warm-up (GARMENT_RELEASE_START_UP_PAGES). The request
            # keeps 1.8x the peak for kernels that map more of a library; the limit 2.4x.
            requests: {cpu: "2", memory: 768Mi}
            limits: {cpu: "2", memory: 1024Mi}
          livenessProbe:
            httpGet: {path: /v2/health/live, port: 8000}
          readinessProbe:
            httpGet: {path: /v2/health/ready, port: 8000}
      volumes:
        - name: tmp
          emptyDir: {sizeLimit: 1Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: garment-classifier
spec:
  selector: {app: garment-classifier}
  ports: [{port: 80, targetPort: 8000}]
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: garment-classifier
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: garment-classifier}
  minReplicas: 1
  maxReplicas: 4
  metrics:
    - type: Resource
      resource: {name: cpu, target: {type: Utilization, averageUtilization: 70}}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: garment-classifier
spec:
  minAvailable: 1
  selector:
    matchLabels: {app: garment-classifier}
