# vip-review workers as a Kubernetes Job: `parallelism` pods, each a worker that reviews videos
# from the shared queue until none is left and then exits 0, so the Job completes when the
# archive is done. The archive is mounted read-only at the paths it was enqueued with; the
# database URL comes from a Secret. A pod that dies (eviction, node loss) loses only the video
# under way: its lease runs out and another pod takes it.
#
#   kubectl create secret generic vip-db --from-literal=url='postgres://vip:…@db/archive'
#   vip-review enqueue /archive/2019/ --db …   # from a machine (or pod) that sees /archive
#   kubectl apply -f deploy/kubernetes-workers.yaml
#   vip-review render --db … --out report/
apiVersion: batch/v1
kind: Job
metadata:
  name: vip-review-workers
spec:
  parallelism: 8
  # Workers end on their own when the queue is empty; any pod ending 0 means the work is done.
  completions: 8
  backoffLimit: 20
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: worker
          image: registry.example/vip-review:0.1.0   # an image with the vip-review binary and FFmpeg's libraries
          args: ["worker", "--db", "$(VIP_DB)", "--scratch", "/scratch", "-q"]
          env:
            - name: VIP_DB
              valueFrom:
                secretKeyRef: { name: vip-db, key: url }
          resources:
            requests: { cpu: "2", memory: 600Mi }
            limits: { memory: 1Gi }               # one video under review takes up to 300 MiB
          volumeMounts:
            - { name: archive, mountPath: /archive, readOnly: true }
            - { name: scratch, mountPath: /scratch }
      volumes:
        - name: archive
          persistentVolumeClaim: { claimName: survey-archive, readOnly: true }
        - name: scratch
          emptyDir: {}
