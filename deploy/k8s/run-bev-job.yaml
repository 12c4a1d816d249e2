# run_bev sharded over an Indexed Job: pod with completion index K runs `--shard K/N` into
# /data/out/K (docs/scale_out.md "Kubernetes"). N is `completions`; keep SHARDS equal to it
# (scripts/validate_k8s.sh checks that).
#
# --resume on every pod: a pod that was evicted, preempted or crashed is recreated for the
# same index (backoffLimitPerIndex) and keeps the frames its predecessor completed.
apiVersion: batch/v1
kind: Job
metadata:
  name: run-bev
  labels:
    app.kubernetes.io/name: bevrt
    app.kubernetes.io/component: run-bev
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  # Retries count per shard: one bad shard cannot use up the others' retries.
  backoffLimitPerIndex: 3
  maxFailedIndexes: 0
  # Exit 2 = some frame was skipped (a corrupt image): retrying cannot fix the data, so fail
  # that index at once; other failures (a killed pod, exit 1 from a lost volume) are retried.
  podFailurePolicy:
    rules:
      - action: FailIndex
        onExitCodes:
          containerName: run-bev
          operator: In
          values: [2]
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
            status: "True"
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bevrt
        app.kubernetes.io/component: run-bev
    spec:
      restartPolicy: Never
      containers:
        - name: run-bev
          # An image with run_bev and merge_bev on PATH and a Vulkan driver (docs/scale_out.md).
          image: registry.example.com/bevrt:latest
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec run_bev --input /data/set --out "/data/out/${JOB_COMPLETION_INDEX}"
              --shard "${JOB_COMPLETION_INDEX}/${SHARDS}" --resume -q ${BEV_ARGS}
          env:
            - name: SHARDS
              value: "4"
            - name: BEV_ARGS
              value: ""
            # The autotune and pipeline caches (~/.cache/bevrt) on the volume: only the first
            # pod of a machine type pays the kernel tuning.
            - name: HOME
              value: /data/home
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: bev-data
