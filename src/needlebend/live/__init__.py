"""Live guidance over OpenIGTLink."""
