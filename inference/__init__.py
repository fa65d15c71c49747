"""mirror_neurons.inference"""
