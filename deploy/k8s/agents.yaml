# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# The run key first: kubectl create secret generic dnmpc-triangle-key --from-literal=run.key=$(openssl rand -hex 32)
apiVersion: v1
kind: Service
metadata:
  name: dnmpc-triangle-agents
spec:
  clusterIP: None
  selector:
    app: dnmpc-triangle
    role: agent
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: dnmpc-triangle-agent
spec:
  serviceName: dnmpc-triangle-agents
  replicas: 3
  ordinals:
    start: 1
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app: dnmpc-triangle
      role: agent
  template:
    metadata:
      labels:
        app: dnmpc-triangle
        role: agent
    spec:
      securityContext:
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: agent
          image: dnmpc:0.1.0
          command:
            - dnmpc
          args:
            - agent
            - /etc/dnmpc/scenario.toml
            - --id
            - $(AGENT_ID)
            - --connect
            - tcp/dnmpc-triangle-supervisor:7447
            - --run
            - triangle
            - --key-file
            - /etc/dnmpc-key/run.key
          volumeMounts:
            - name: scenario
              mountPath: /etc/dnmpc
              readOnly: true
            - name: run-key
              mountPath: /etc/dnmpc-key
              readOnly: true
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
          env:
            - name: AGENT_ID
              valueFrom:
                fieldRef:
                  fieldPath: metadata.labels['apps.kubernetes.io/pod-index']
      volumes:
        - name: scenario
          configMap:
            name: dnmpc-triangle-scenario
        - name: run-key
          secret:
            secretName: dnmpc-triangle-key
            defaultMode: 288
