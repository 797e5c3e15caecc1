# MLflow through Lightning's MLFlowLogger. tracking_uri null: MLFLOW_TRACKING_URI, else
# sqlite:///<project root>/mlflow.db (in a DVC stage the workspace DVC runs from, so that
# queued experiments log there too). artifact_location null: mlartifacts/ beside the
# SQLite file (a server chooses its own).
enabled: true
experiment_name: uwpose
tracking_uri: null
artifact_location: null
log_checkpoint: true      # best.ckpt as a run artifact
