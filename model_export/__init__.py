"""Offline tools: the torch ELD model, training, ONNX export and evaluation."""
