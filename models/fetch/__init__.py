"""The Fetch model: converter from gymnasium-robotics MJCF to a Drake URDF (convert_fetch.py)."""
