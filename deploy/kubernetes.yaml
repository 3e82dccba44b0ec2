# One replica per 2 CPU cores: the service runs fusion and ONNX Runtime on 2 threads.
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
      containers:
        - name: service
          image: garment-classifier:latest
          ports: [{containerPort: 8000}]
          env:
            - {name: GARMENT_MAX_CONCURRENT_REQUESTS, value: "2"}
            - {name: GARMENT_MAX_BODY_BYTES, value: "268435456"}
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {cpu: "2", memory: 4Gi}
          livenessProbe:
            httpGet: {path: /v2/health/live, port: 8000}
          readinessProbe:
            httpGet: {path: /v2/health/ready, port: 8000}
---
apiVersion: v1
kind: Service
metadata:
  name: garment-classifier
spec:
  selector: {app: garment-classifier}
  ports: [{port: 80, targetPort: 8000}]
