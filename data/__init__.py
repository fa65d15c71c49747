"""mirror_neurons.data"""
