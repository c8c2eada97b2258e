# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# The run key first: kubectl create secret generic dnmpc-triangle-key --from-literal=run.key=$(openssl rand -hex 32)
apiVersion: apps/v1
kind: Deployment
metadata:
  name: dnmpc-triangle-supervisor
spec:
  replicas: 1
  selector:
    matchLabels:
      app: dnmpc-triangle
      role: supervisor
  template:
    metadata:
      labels:
        app: dnmpc-triangle
        role: supervisor
    spec:
      securityContext:
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: supervisor
          image: dnmpc:0.1.0
          command:
            - dnmpc
          args:
            - supervisor
            - /etc/dnmpc/scenario.toml
            - --listen
            - tcp/0.0.0.0:7447
            - --run
            - triangle
            - --out
            - /runs/triangle
            - --clock
            - lockstep
            - --key-file
            - /etc/dnmpc-key/run.key
          volumeMounts:
            - name: scenario
              mountPath: /etc/dnmpc
              readOnly: true
            - name: run-key
              mountPath: /etc/dnmpc-key
              readOnly: true
            - name: runs
              mountPath: /runs
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
          ports:
            - containerPort: 7447
              name: zenoh
      volumes:
        - name: scenario
          configMap:
            name: dnmpc-triangle-scenario
        - name: run-key
          secret:
            secretName: dnmpc-triangle-key
            defaultMode: 288
        - name: runs
          emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: dnmpc-triangle-supervisor
spec:
  selector:
    app: dnmpc-triangle
    role: supervisor
  ports:
    - name: zenoh
      port: 7447
      targetPort: 7447
