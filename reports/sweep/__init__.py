"""mirror_neurons.reports.sweep"""
