"""mirror_neurons.model"""
