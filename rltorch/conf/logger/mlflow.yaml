# TensorBoard plus MLflow (pip install -c constraints.txt -e .[mlflow]): the same tags at the same steps,
# the flattened config as the run's parameters, images as MLflow images. One MLflow run per rltorch run,
# in experiment `tracker_project`; a resumed run continues its MLflow run. View: mlflow ui --backend-store-uri <uri>
defaults:
  - /schema/logger/logger@_here_
tracker: mlflow
mlflow_tracking_uri: sqlite:///mlflow.db  # in the working directory; any MLflow store or server works
