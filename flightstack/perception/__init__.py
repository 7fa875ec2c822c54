"""Local perception: neighbour tracking from LiDAR returns, payload tracking from camera
detections, cable tension from the hook's load cell."""
