# The merge of the run-bev Indexed Job's shards. Kubernetes has no job-to-job dependency, so
# the merge pod's init container waits for the run-bev Job's Complete condition (kubectl
# wait, hence the ServiceAccount allowed to read Jobs).
# Apply it with (or after) run-bev-job.yaml; docs/scale_out.md "Kubernetes".
apiVersion: v1
kind: ServiceAccount
metadata:
  name: bev-merge
  labels:
    app.kubernetes.io/name: bevrt
---
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: bev-merge-read-jobs
  labels:
    app.kubernetes.io/name: bevrt
rules:
  - apiGroups: ["batch"]
    resources: ["jobs"]
    verbs: ["get", "list", "watch"]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: bev-merge-read-jobs
  labels:
    app.kubernetes.io/name: bevrt
subjects:
  - kind: ServiceAccount
    name: bev-merge
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: bev-merge-read-jobs
---
apiVersion: batch/v1
kind: Job
metadata:
  name: merge-bev
  labels:
    app.kubernetes.io/name: bevrt
    app.kubernetes.io/component: merge-bev
spec:
  completions: 1
  backoffLimit: 2
  # The whole wait plus the merge: size it above the shards' running time.
  activeDeadlineSeconds: 172800
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bevrt
        app.kubernetes.io/component: merge-bev
    spec:
      serviceAccountName: bev-merge
      restartPolicy: Never
      initContainers:
        - name: wait-for-shards
          image: registry.k8s.io/kubectl:v1.33.0
          # Complete = every index succeeded. No shell in this image: when run-bev fails
          # instead, the wait runs until the merge Job's activeDeadlineSeconds ends it.
          command: ["kubectl", "wait", "--for=condition=Complete", "job/run-bev", "--timeout=-1s"]
      containers:
        - name: merge-bev
          image: registry.example.com/bevrt:latest
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          # The shard folders 0..SHARDS-1, merged into /data/out/merged; --force: a re-run
          # overwrites the previous merge. `$$(` is Kubernetes' escape for the shell's `$(`
          # (a bare `$(NAME)` would be read as a variable reference).
          args:
            - >-
              exec merge_bev $$(seq -f "/data/out/%g" 0 $$((SHARDS - 1)))
              --out /data/out/merged --input /data/set --force
          env:
            - name: SHARDS
              value: "4"
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: bev-data
