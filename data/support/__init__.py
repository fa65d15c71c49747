"""mirror_neurons.data.support"""
