"""Hermite-VLA models: observation encoder, action expert, flow / reg / ch / dh heads."""
