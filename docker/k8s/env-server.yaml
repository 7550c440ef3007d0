# The env-server fleet: a Deployment of replicas behind a headless Service.
# The Service has no cluster IP: its name resolves to every ready replica's
# address, and the agent makes each address a server of its own (instances
# are stateful, so no load balancer may pick a replica per request).
#   kubectl create secret generic env-server-token --from-literal=token="$(openssl rand -hex 32)"
#   kubectl apply -f docker/k8s/env-server.yaml
apiVersion: apps/v1
kind: Deployment
metadata:
  name: env-server
  labels:
    app.kubernetes.io/name: env-server
spec:
  replicas: 3
  selector:
    matchLabels:
      app.kubernetes.io/name: env-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: env-server
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: env-server
          image: env-server:latest
          imagePullPolicy: IfNotPresent
          ports:
            - name: http
              containerPort: 8000
          env:
            - name: ENV_SERVER_TOKEN_FILE
              value: /run/secrets/env-server/token
            # The names agents use: the Service's, short and in full.
            - name: POD_NAMESPACE
              valueFrom:
                fieldRef:
                  fieldPath: metadata.namespace
            - name: ENV_SERVER_ALLOW_HOSTS
              value: env-server,env-server.$(POD_NAMESPACE).svc,env-server.$(POD_NAMESPACE).svc.cluster.local
          volumeMounts:
            - name: token
              mountPath: /run/secrets/env-server
              readOnly: true
            - name: tmp
              mountPath: /tmp
          # The probes' Host is one the server always answers (not the pod's IP).
          readinessProbe:
            httpGet:
              path: /v1/health
              port: http
              httpHeaders:
                - name: Host
                  value: localhost
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /v1/health
              port: http
              httpHeaders:
                - name: Host
                  value: localhost
            initialDelaySeconds: 30
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          # One replica steps about 16 CartPole actors per core (docs/DEPLOY.md).
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        - name: token
          secret:
            secretName: env-server-token
        - name: tmp
          emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: env-server
  labels:
    app.kubernetes.io/name: env-server
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: env-server
  ports:
    - name: http
      port: 8000
      targetPort: http
