backend: ultralytics
# A .pt saved after model.set_classes([...]) (carries its text features), or a model yaml
# (e.g. yolov8s-worldv2.yaml) for random weights. Nothing is downloaded: see docs/ultralytics.md.
weights: models/yolov8s-worldv2.pt
conf: 0.25
iou: 0.7
imgsz: 640
batch_size: 8
device: cpu
max_det: 100
merge_iou: 0.5
filter_to_classes: true
