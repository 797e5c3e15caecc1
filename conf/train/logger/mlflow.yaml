# MLflow through Lightning's MLFlowLogger. tracking_uri null: MLFLOW_TRACKING_URI, else
# sqlite:///<project root>/mlflow.db. artifact_location null: mlartifacts/ beside the
# SQLite file (a server chooses its own).
enabled: true
experiment_name: uwpose
tracking_uri: null
artifact_location: null
log_checkpoint: true      # best.ckpt as a run artifact
