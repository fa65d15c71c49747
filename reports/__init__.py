"""mirror_neurons.reports"""
