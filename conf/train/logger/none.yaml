# No experiment tracking (train_summary.json still written; mlflow_run_id null).
enabled: false
